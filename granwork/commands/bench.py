"""granwork bench: time per material evaluation against error (speed), and the accuracy study."""
from __future__ import annotations

import argparse
import json

from .. import bench
from .common import add_model_options, model_from_args, positive_int, positive_float

EXAMPLES = """examples:
  granwork bench speed                       # 50 materials, published fidelity, both engines
  granwork bench speed --materials 100 --omegas 10 20
  granwork bench speed --engine lammps --json"""


def add_parser(sub):
    p = sub.add_parser("bench", help="benchmarks: speed (time per material) and accuracy",
                       description=__doc__, epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("what", choices=["speed"], help="which benchmark")
    p.add_argument("--materials", type=positive_int("--materials", 2), default=50,
                   help="materials timed (published ones first, then random; default 50)")
    p.add_argument("--omegas", type=positive_float("--omegas"), nargs="+", default=[10.0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    add_model_options(p, omega=False)
    p.set_defaults(engine=None)
    return p


def run(args) -> int:
    model = model_from_args(args)
    engines = [args.engine] if args.engine else ["lammps", "linear"]
    rows = [bench.speed(model, e, args.materials, args.omegas, args.seed) for e in engines]
    if args.json:
        for r in rows:
            print(json.dumps(r))
    else:
        print(f"time per material evaluation (relaxation + 4 cases per omega), fidelity {args.fidelity}")
        print(bench.format_speed(rows))
    return 0
