"""granwork tolerance: a material's F when every stiffness is off by N(0, sigma) (a fabrication
error), clipped to [1, 10]: quantiles over trials for each sigma, and their distribution
(granwork.design.tolerance). The linear engine scores the trials by default (~2 ms each); the first
--md-check trials of every sigma are scored by MD too and the largest |F_MD - F_linear| is printed."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from granwork.analysis.common import jsonable
from granwork.errors import InputError
from granwork.measure.objectives import Objective, parse_objectives
from granwork.system.material import load_materials
from granwork.system.model import validate
from granwork.commands.common import add_model_options, model_from_args, positive_int

EXAMPLES = """examples:
  granwork tolerance polished.json --sigma 0.05 --trials 200
  granwork tolerance polished.json --sigma 0.01,0.02,0.05 --trials 200 --seed 3 --plot tolerance.png
  granwork tolerance best.json --objectives nand@10,nand@20 --sigma 0.05 --trials 20 --engine lammps --json"""

MAX_TRIALS = 100000


def _sigmas(text: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--sigma must be comma-separated numbers in (0, 9], got {text!r}") from None
    if not vals or any(not 0 < v <= 9 for v in vals):
        raise argparse.ArgumentTypeError(f"--sigma must be comma-separated numbers in (0, 9], got {text!r}")
    return vals


def add_parser(sub):
    p = sub.add_parser("tolerance", help="F under N(0, sigma) errors of every stiffness: quantiles and figure",
                       description=__doc__, epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("material", metavar="MATERIAL", help="material JSON (from a batch, --index picks one)")
    p.add_argument("--index", type=positive_int("--index", 0), default=0, help="which material of a batch (default 0)")
    p.add_argument("--objectives", default="nand",
                   help="comma-separated GATE@OMEGA list (default: nand at the material's omega)")
    p.add_argument("--sigma", type=_sigmas, required=True, metavar="S[,S...]", help="stiffness error(s)")
    p.add_argument("--trials", type=positive_int("--trials"), default=100, help="perturbations per sigma (default 100)")
    p.add_argument("--seed", type=positive_int("--seed", 0), default=0, help="seed of the perturbations (default 0)")
    p.add_argument("--md-check", type=positive_int("--md-check", 0), default=10,
                   help="with the linear engine: trials per sigma scored by MD too (default 10)")
    p.add_argument("--plot", metavar="FILE", help="write the distribution of F against sigma (PNG or PDF)")
    p.add_argument("--json", action="store_true", help="one JSON object (with every trial's F)")
    add_model_options(p)
    p.set_defaults(engine="linear")
    return p


def run(args) -> int:
    if args.trials > MAX_TRIALS:
        raise InputError("--trials", f"must be at most {MAX_TRIALS}, got {args.trials}")
    if args.engine not in ("linear", "lammps"):
        raise InputError("--engine", "must be linear (default, MD-checked on --md-check trials) or lammps")
    materials, _ = load_materials(args.material)
    if args.index >= len(materials):
        raise InputError("--index", f"must be below the {len(materials)} material(s) of {args.material}, got {args.index}")
    m = materials[args.index]
    model = model_from_args(args)
    objectives = tuple(Objective(o.gate, o.drive(m.omega, model.omega))
                       for o in parse_objectives(args.objectives, "--objectives"))
    validate(model, m.lattice, list(dict.fromkeys(o.omega for o in objectives)))
    if args.plot:
        out = Path(args.plot)
        if out.suffix not in (".png", ".pdf") or not out.parent.is_dir():
            raise InputError("--plot", f"{out}: must be a .png or .pdf file in an existing folder")
    from granwork.design.tolerance import tolerance
    res = tolerance(m, model, objectives, args.sigma, args.trials, args.seed, args.engine, args.md_check)
    res["objectives"] = [o.label for o in objectives]
    if args.plot:
        from granwork.figures import design as fig_design
        fig_design.save(fig_design.tolerance([(Path(args.material).stem, res)]), args.plot)
    if args.json:
        print(json.dumps(res, default=jsonable))
        return 0
    nom = res["nominal"]
    md_text = "not scored" if nom["md"] is None else f"{nom['md']:.2f}"
    print(f"nominal F: MD {md_text}, linear {nom['linear']:.2f}; trials scored by the {res['engine']} engine "
          f"({args.trials} per sigma, seed {args.seed})", file=sys.stdout)
    for row in res["sigmas"]:
        q = "  ".join(f"q{k}={v:.2f}" for k, v in row["quantiles"].items())
        line = f"sigma {row['sigma']:g}: mean F {row['mean']:.3f}  {q}"
        if row["md_check"]:
            c = row["md_check"]
            line += f"  (MD check of {c['trials']} trials: max |F_MD - F_linear| = {c['max_abs_diff']:.2f})"
        print(line)
    return 0
