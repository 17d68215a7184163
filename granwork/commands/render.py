"""granwork render: write the LAMMPS inputs of a material, ready for `lmp -in FILE`."""
from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

from .. import __version__, render
from ..errors import InputError
from ..material import load_materials
from ..model import validate
from .common import add_model_options, given, model_from_args, positive_float

EXAMPLES = """examples:
  granwork render best.json --out inputs/
  granwork render best.json --out inputs/ --omegas 10 20
  cd inputs && lmp -in case_11_w10.lmp && cd .. && granwork evaluate --from-dumps inputs/"""


def add_parser(sub):
    p = sub.add_parser("render", help="write self-contained LAMMPS inputs of a material",
                       description=__doc__, epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("material", help="material JSON (one material)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the inputs (created if missing)")
    p.add_argument("--omegas", type=positive_float("--omegas"), nargs="+", metavar="W",
                   help="one set of case files per omega (default: --omega, the material's, or 10)")
    add_model_options(p)
    return p


def write_atomically(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def run(args) -> int:
    materials, batch = load_materials(args.material)
    if batch and len(materials) != 1:
        raise InputError(args.material, f"holds {len(materials)} materials; render takes one")
    m = materials[0]
    model = model_from_args(args, m)  # flags > the material file's model > defaults
    if args.omegas or args.omega:
        omegas = list(args.omegas or [args.omega])
    elif m.scoring is not None and m.scoring.objectives:  # the frequencies the material was scored at
        omegas = m.scoring.omegas(m.omega, model.omega)
    else:
        omegas = [m.omega or model.omega]
    validate(model, m.lattice, omegas)
    model = model.for_omegas(m.lattice, omegas)
    if given(args, "engine") and args.engine != "lammps":
        raise InputError("--engine", "render writes LAMMPS inputs; use --engine lammps")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError("--out", f"{out} exists and is not a folder")
    files = render.files(m, model, omegas)
    files["granwork.json"] = json.dumps({"granwork": __version__, "material": m.to_dict() | {"rows": m.rows, "cols": m.cols},
                                         "model": model.to_dict(), "omegas": omegas,
                                         "inputs": sorted(k for k in files if k.endswith(".lmp"))}, indent=1)
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name, text in files.items():
            write_atomically(out / name, text)
    except OSError as err:
        raise InputError("--out", f"cannot write to {out} ({err.strerror or err})") from None
    print(f"wrote {len(files)} files to {out}: " + " ".join(sorted(files)))
    return 0
