"""A material: per-disk stiffnesses on a lattice and its ports; validated JSON in and out.

File format (the entries of tests/data/single_nand_seed*.json)::

    {"stiffness": [30 numbers in [1, 10]], "input1": i, "input2": j,
     "rows": 5, "cols": 6, "source": 3, "output": 27,      # optional
     "omega": 10.0, "phase": 0.0}                           # optional drive overrides

A file holding ``{"materials": [...]}`` is a batch. A material may carry how it was scored:
``"model"`` and ``"objectives"`` (granwork.system.provenance), which ``evaluate``, ``render`` and the
analyses use unless the command line says otherwise. Other recorded results that travel with a
material (``fitness``, ``age``, ``gains``, ...) are accepted and ignored.
"""
from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from granwork.errors import InputError
from granwork.system.geometry import MIN_COLS, Lattice
from granwork.system.provenance import Scoring, parse as parse_scoring

K_MIN, K_MAX = 1.0, 10.0
MAX_SIDE = 200
PHYSICS_KEYS = {"stiffness", "input1", "input2", "rows", "cols", "source", "output", "omega", "phase"}
SCORING_KEYS = {"model", "objectives"}
METADATA_KEYS = {"fitness", "age", "gains", "origin", "seconds", "name", "comment", "id"}


@functools.lru_cache(maxsize=64)
def _lattice(rows: int, cols: int) -> Lattice:
    """One (immutable) Lattice per size, shared: its cached properties then serve every material."""
    return Lattice(rows, cols)


@dataclass(frozen=True)
class Material:
    stiffness: tuple[float, ...]
    input1: int
    input2: int
    rows: int = 5
    cols: int = 6
    source: int | None = None
    output: int | None = None
    omega: float | None = None  # drive frequency carried by the material (evolved); None: the model's
    phase: float | None = None  # phase offset of input 2 against input 1, radians; None: the model's
    name: str = field(default="", compare=False)
    # how the material was scored (its file's "model" and "objectives"); not part of the material
    scoring: Scoring | None = field(default=None, compare=False)

    @property
    def lattice(self) -> Lattice:
        return _lattice(self.rows, self.cols)

    @property
    def n(self) -> int:
        return self.rows * self.cols

    @property
    def source_index(self) -> int:
        return self.lattice.default_source if self.source is None else self.source

    @property
    def output_index(self) -> int:
        return self.lattice.default_output if self.output is None else self.output

    @property
    def k(self) -> np.ndarray:
        """Stiffnesses as an array, shape ``[n]``."""
        return np.asarray(self.stiffness, dtype=float)

    def to_dict(self) -> dict[str, Any]:
        # spelled out: the evolution makes one per evaluated genome (the generic loop cost twice this)
        d: dict[str, Any] = {"stiffness": list(map(float, self.stiffness)),
                             "input1": self.input1, "input2": self.input2}
        if self.rows != 5 or self.cols != 6:
            d["rows"], d["cols"] = self.rows, self.cols
        if self.source is not None:
            d["source"] = self.source
        if self.output is not None:
            d["output"] = self.output
        if self.omega is not None:
            d["omega"] = self.omega
        if self.phase is not None:
            d["phase"] = self.phase
        if self.scoring is not None:
            d.update(self.scoring.to_dict())
        return d

    def with_(self, **changes) -> "Material":
        d = self.to_dict()
        d.update({"rows": self.rows, "cols": self.cols})
        d.update(changes)
        return from_dict(d)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v: Any) -> bool:
    return (isinstance(v, (int, float)) and not isinstance(v, bool))


def _finite(v: Any) -> bool:
    """A real number that is finite as a float (an int too large for a float is not)."""
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def _int_field(d: dict, key: str, where: str, lo: int, hi: int, default=None) -> int | None:
    if key not in d:
        return default
    v = d[key]
    if not _is_int(v):
        raise InputError(f"{where}{key}", f"must be an integer in [{lo}, {hi}], got {json.dumps(v)}")
    if not lo <= v <= hi:
        raise InputError(f"{where}{key}", f"must be an integer in [{lo}, {hi}], got {v}")
    return v


def from_dict(d: Any, where: str = "") -> Material:
    """Validate one material dictionary. ``where`` prefixes field names in errors ("materials[3].")."""
    if not isinstance(d, dict):
        raise InputError(where.rstrip(".") or "material", "must be a JSON object with 'stiffness', 'input1', 'input2'")
    unknown = sorted(set(d) - PHYSICS_KEYS - SCORING_KEYS - METADATA_KEYS)
    if unknown:
        allowed = ", ".join(sorted(PHYSICS_KEYS | SCORING_KEYS))
        raise InputError(f"{where}{unknown[0]}", f"unknown key (allowed: {allowed})")
    for key in ("stiffness", "input1", "input2"):
        if key not in d:
            raise InputError(f"{where}{key}", "is required")
    rows = _int_field(d, "rows", where, 2, MAX_SIDE, 5)
    cols = _int_field(d, "cols", where, MIN_COLS, MAX_SIDE, 6)
    lat = Lattice(rows, cols)
    n = lat.n
    ks = d["stiffness"]
    if not isinstance(ks, list):
        raise InputError(f"{where}stiffness", f"must be a list of {n} numbers in [{K_MIN:g}, {K_MAX:g}]")
    if len(ks) != n:
        raise InputError(f"{where}stiffness",
                         f"must have {n} values for a {rows} x {cols} lattice, got {len(ks)}")
    for i, v in enumerate(ks):
        if not _is_real(v) or not _finite(v) or not K_MIN <= v <= K_MAX:
            raise InputError(f"{where}stiffness[{i}]",
                             f"must be a finite number in [{K_MIN:g}, {K_MAX:g}], got {json.dumps(v)}")
    source = _int_field(d, "source", where, 0, n - 1)
    output = _int_field(d, "output", where, 0, n - 1)
    src = lat.default_source if source is None else source
    out = lat.default_output if output is None else output
    if src == out:
        raise InputError(f"{where}output", f"must differ from the source ({src})")
    in1 = _int_field(d, "input1", where, 0, n - 1)
    in2 = _int_field(d, "input2", where, 0, n - 1)
    for key, v in (("input1", in1), ("input2", in2)):
        if v in (src, out):
            raise InputError(f"{where}{key}", f"must not be the source ({src}) or the output ({out}), got {v}")
    if in1 == in2:
        raise InputError(f"{where}input2", f"must differ from input1 ({in1})")
    omega = d.get("omega")
    if omega is not None and (not _is_real(omega) or not _finite(omega) or omega <= 0):
        raise InputError(f"{where}omega", f"must be a finite number > 0, got {json.dumps(omega)}")
    phase = d.get("phase")
    if phase is not None and (not _is_real(phase) or not _finite(phase)):
        raise InputError(f"{where}phase", f"must be a finite number (radians), got {json.dumps(phase)}")
    name = d.get("name", "")
    return Material(tuple(float(v) for v in ks), in1, in2, rows, cols, source, output,
                    None if omega is None else float(omega), None if phase is None else float(phase),
                    name=str(name) if isinstance(name, str) else "", scoring=parse_scoring(d, where))


def _reject_constant(token: str):
    raise ValueError(f"{token} is not a number JSON allows")


class _DuplicateKey(ValueError):
    pass


def _no_duplicates(pairs):
    d = {}
    for key, value in pairs:
        if key in d:
            raise _DuplicateKey(key)
        d[key] = value
    return d


def parse_json_text(text: str, label: str) -> Any:
    try:
        return json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_no_duplicates)
    except _DuplicateKey as err:  # a file that says two things: refuse it rather than take the last
        raise InputError(f"{label}: {err.args[0]}", "duplicate key (each key may appear once)") from None
    except RecursionError:
        raise InputError(label, "is nested too deeply") from None
    except (json.JSONDecodeError, ValueError) as err:
        raise InputError(label, f"is not valid JSON ({err})") from None


def read_json(path: str | Path) -> Any:
    from granwork.files import read_text
    text = read_text(path, "JSON")
    if not text.strip():
        raise InputError(str(path), "is empty, expected a JSON material or {\"materials\": [...]}")
    return parse_json_text(text, str(path))


def materials_from_json(data: Any) -> tuple[list[Material], bool]:
    """Materials from parsed JSON: a single material or a batch. Returns (materials, is_batch)."""
    if isinstance(data, dict) and "materials" in data and "stiffness" not in data:
        items = data["materials"]
        if not isinstance(items, list) or not items:
            raise InputError("materials", "must be a non-empty list of materials")
        return [from_dict(m, f"materials[{i}].") for i, m in enumerate(items)], True
    return [from_dict(data)], False


def load_materials(path: str | Path) -> tuple[list[Material], bool]:
    return materials_from_json(read_json(path))


def dump_material(m: Material) -> str:
    return json.dumps(m.to_dict())
