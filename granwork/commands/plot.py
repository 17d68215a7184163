"""granwork plot: fitness per generation, clades and Pareto fronts of evolution runs (PNG or PDF)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from granwork.errors import InputError
from granwork.commands.common import open_run

EXAMPLES = """examples:
  granwork plot runs/single_nand-seed1 --out figures/
  granwork plot runs/single_nand-seed{1,2,3,4,5} --out figures/ --pdf   # mean and spread over seeds
  granwork plot runs/memetic-seed1 runs/plain-seed1 --compare --out figures/   # beside each other

Writes fitness.png (best and mean per generation; several runs: mean and spread, Fig. 4a), and per
run NAME-clades.png (best of each clade over time with extinctions, Fig. 4b) and NAME-pareto.png
(Pareto fronts at three stages with the knee, Fig. 10; one objective: the age-fitness fronts).
--compare: fitness.png shows every run's own best and mean instead of their mean and spread."""


def add_parser(sub):
    p = sub.add_parser("plot", help="figures of evolution runs", description=__doc__, epilog=EXAMPLES,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", metavar="RUN", help="run folders (or their run.h5)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the figures (created)")
    p.add_argument("--pdf", action="store_true", help="PDF as well as PNG")
    p.add_argument("--compare", action="store_true",
                   help="fitness.png: each run's curves beside the others' (not their mean and spread)")
    return p


def run(args) -> int:
    from granwork.figures import evolution as fe
    runs = []
    for r in args.runs:
        runs.append(open_run(r))
    labels = runs[0].objectives
    for r in runs[1:]:
        if r.objectives != labels:
            raise InputError("RUN", f"{r.folder}: objectives {r.objectives} differ from {labels} of {runs[0].folder}")
    names = [r.name for r in runs]
    if len(set(names)) != len(names):  # two run.h5 paths in equally named folders
        names = [f"{i}-{n}" for i, n in enumerate(names)]
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError("--out", f"{out}: cannot be created ({err.strerror})") from None
    formats = ("png", "pdf") if args.pdf else ("png",)
    written = fe.save(fe.compare(runs) if args.compare else fe.fitness(runs), out / "fitness", formats)
    for name, r in zip(names, runs):
        written += fe.save(fe.clades(r), out / f"{name}-clades", formats)
        written += fe.save(fe.pareto(r), out / f"{name}-pareto", formats)
    for p in written:
        print(p, file=sys.stdout)
    return 0
