"""granwork render: write the LAMMPS inputs of a material, ready for `lmp -in FILE`."""
from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

from granwork import __version__
from granwork.linear import orbit
from granwork.md import render
from granwork.errors import InputError
from granwork.system.material import load_materials
from granwork.system.drive import CASES
from granwork.system.model import validate
from granwork.commands.common import add_model_options, given, model_from_args, positive_float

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


def material_inputs(m, model, omegas) -> dict[str, str]:
    """Every LAMMPS input of a material (``render.files``), with the initial states of a
    warm-starting model computed here, so the renderer only writes text."""
    model = model.for_omegas(m.lattice, omegas)  # counted in steps, the window long enough
    warm = None
    if model.warm_start or model.relax_newton:
        # the numpy relaxation lands on LAMMPS's FIRE minimum to ~1e-14 (tests/test_reference.py)
        # and is the exact minimum relax_newton refines to
        from granwork.linear.discrete import initial_states
        from granwork.linear.engine import LinearEngine
        relaxed = LinearEngine().relax(m, model).relaxed
        if model.orbit_warm_start:
            # the MD engine's start, the nonlinear orbit where asked (granwork.linear.orbit)
            from granwork.linear import orbit

            def initial_states(m, model, relaxed, scene):  # noqa: F811
                return orbit.initial_states(m, model, relaxed, scene, model.orbit_start)[0]
        warm = (relaxed, None if not model.warm_start else
                {(c, float(w)): initial_states(m, model, relaxed, ((c, float(w)),)) for w in omegas for c in CASES})
    return render.files(m, model, omegas, warm)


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
    files = material_inputs(m, model, omegas)
    files["granwork.json"] = json.dumps({"granwork": __version__, "material": m.to_dict() | {"rows": m.rows, "cols": m.cols},
                                         "model": model.to_dict(), "omegas": omegas,
                                         "orbit_harmonics": orbit.START_HARMONICS,
                                         "inputs": sorted(k for k in files if k.endswith(".lmp"))}, indent=1)
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name, text in files.items():
            write_atomically(out / name, text)
    except OSError as err:
        raise InputError("--out", f"cannot write to {out} ({err.strerror or err})") from None
    print(f"wrote {len(files)} files to {out}: " + " ".join(sorted(files)))
    return 0
