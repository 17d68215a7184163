"""Helpers shared by the analysis commands: value ranges, one material, the output folder."""
from __future__ import annotations

import csv
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from granwork.errors import InputError
from granwork.system.model import Model
from granwork.system.material import Material, load_materials

MAX_POINTS = 10_000


def parse_range(text: str, field: str, step_required: bool = False, default_step: float = 1.0,
                positive: bool = False) -> list[float]:
    """``START:STOP[:STEP]`` (both ends included, as the paper's 1 ... 54) or a single value.

    Raises InputError naming ``field`` for anything else: non-numbers, a step <= 0, STOP < START.
    """
    form = "START:STOP:STEP" if step_required else "START:STOP[:STEP]"
    parts = str(text).split(":")
    if len(parts) == 1 and not step_required:
        parts = [parts[0], parts[0]]
    if len(parts) not in ((3,) if step_required else (2, 3)):
        raise InputError(field, f"must be {form}, got {text!r}")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise InputError(field, f"must be {form} with numbers, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise InputError(field, f"must be finite numbers, got {text!r}")
    start, stop = values[0], values[1]
    step = values[2] if len(values) == 3 else default_step
    if step <= 0:
        raise InputError(field, f"STEP must be > 0, got {step:g}")
    if stop < start:
        raise InputError(field, f"STOP must be >= START, got {start:g}:{stop:g}")
    count = int(math.floor((stop - start) / step + 1e-9)) + 1
    if count > MAX_POINTS:
        raise InputError(field, f"gives {count} values, more than {MAX_POINTS}")
    out = [round(start + i * step, 12) for i in range(count)]
    if positive and out[0] <= 0:
        raise InputError(field, f"values must be > 0, got {out[0]:g}")
    return out


def one_material(path: str) -> Material:
    """The single material of a file (a batch must hold exactly one)."""
    materials, batch = load_materials(path)
    if batch and len(materials) != 1:
        raise InputError(path, f"holds {len(materials)} materials; this command takes one "
                               "(extract it to its own file)")
    return materials[0]


def output_dir(path: str) -> Path:
    """The ``--out`` folder, created if missing; InputError if it cannot be."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise InputError("--out", f"{out} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError("--out", f"cannot create {out} ({err.strerror or err})") from None
    if not os.access(out, os.W_OK):
        raise InputError("--out", f"{out} is not writable")
    return out


def _atomic(path: Path, write) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence]) -> Path:
    """A CSV file with a header row; floats written with full precision (repr)."""
    def cell(v):
        if isinstance(v, (float, np.floating)):
            return repr(float(v))
        return v

    def write(fh):
        w = csv.writer(fh)
        w.writerow(header)
        for row in rows:
            w.writerow([cell(v) for v in row])
    _atomic(path, write)
    return path


def write_json(path: Path, data) -> Path:
    _atomic(path, lambda fh: fh.write(json.dumps(data, indent=1, default=jsonable) + "\n"))
    return path


def jsonable(v):
    """numpy scalars/arrays to JSON; inf and nan to None (JSON has neither)."""
    if isinstance(v, np.ndarray):
        return [jsonable(x) for x in v.tolist()]
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    return v


def json_line(rec: dict) -> str:
    return json.dumps(jsonable(rec))


def add_output_options(p) -> None:
    """--out DIR, --json and --format, shared by the analysis commands."""
    g = p.add_argument_group("output")
    g.add_argument("--out", required=True, metavar="DIR", help="folder for the data and the figure (created if missing)")
    g.add_argument("--json", action="store_true", help="print the data rows as JSON lines on stdout")
    g.add_argument("--format", default="png", choices=["png", "pdf", "svg"], help="figure format (default png)")
    g.add_argument("--no-figure", action="store_true", help="write the data only")


def drive_omega(args, m, model) -> float:
    """--omega, else the material's own, else the model's (10)."""
    return float(getattr(args, "omega", None) or m.omega or model.omega)


def material_label(m: Material, path: str) -> Material:
    """The material with a display name (its file's stem) when it has none."""
    if m.name:
        return m
    from dataclasses import replace
    return replace(m, name=Path(path).stem)


def material_and_model(args) -> tuple[Material, Model]:
    """The command's material (named after its file) and model: the options given, else the
    material file's model and engine, else the defaults (``commands.common.model_from_args``).
    ``args.engine`` is set to the engine chosen that way; the model is counted in steps on the
    material's lattice."""
    from granwork.commands.common import engine_from_args, model_from_args
    m = material_label(one_material(args.material), args.material)
    args.engine = engine_from_args(args, m)
    return m, model_from_args(args, m).resolve(m.lattice)


def material_model_omega(args) -> tuple[Material, Model, float]:
    """As ``material_and_model`` plus the drive frequency, validated against the model."""
    from granwork.system.model import validate
    m, model = material_and_model(args)
    w = drive_omega(args, m, model)
    validate(model, m.lattice, [w])
    return m, model, w
