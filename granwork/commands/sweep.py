"""granwork sweep: gains, fitness and NAND-ness of a material against the drive frequency, peaks
marked (the paper's Fig. 7). All frequencies share one relaxation."""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from granwork.analysis.common import (material_and_model, add_output_options, json_line, output_dir,
                               parse_range, write_csv, write_json)
from granwork.analysis.sweep import peaks, sweep
from granwork.md.engine import SimulationFailed
from granwork.evaluation import make_engine
from granwork.system.model import validate
from granwork.measure.score import CASES
from granwork.commands.common import add_model_options

EXAMPLES = """examples:
  granwork sweep best.json --omegas 1:54 --out figs/            # the paper's omega = 1, 2, ..., 54
  granwork sweep best.json --omegas 5:30:0.5 --engine linear --out figs/ --json

writes: sweep.csv (omega, G00, G01, G10, G11, fitness, nandness), sweep.json, sweep.png
--json rows: {"omega": w, "gains": {"00": ..}, "nandness": M, "fitness": F}"""


def add_parser(sub):
    p = sub.add_parser("sweep", help="gains and NAND-ness against omega (Fig. 7)", description=__doc__,
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("material", help="material JSON (one material)")
    p.add_argument("--omegas", default="1:54:1", metavar="START:STOP[:STEP]",
                   help="angular frequencies, both ends included (default 1:54:1, step default 1)")
    p.add_argument("--peak-prominence", type=_prominence, default=0.3, metavar="DECADES",
                   help="a NAND-ness peak must stand this many decades above its surroundings (default 0.3)")
    add_output_options(p)
    add_model_options(p, omega=False)
    return p


def _prominence(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not math.isfinite(v) or v < 0:
        raise argparse.ArgumentTypeError(f"--peak-prominence must be a finite number >= 0, got {text!r}")
    return v


def run(args) -> int:
    m, model = material_and_model(args)
    omegas = parse_range(args.omegas, "--omegas", positive=True)
    validate(model, m.lattice, omegas)
    out = output_dir(args.out)
    engine = make_engine(args.engine)
    try:
        sw = sweep(m, model, omegas, engine)
    except SimulationFailed as err:
        print(f"granwork sweep: simulation failed: {err}", file=sys.stderr)
        return 1
    # peaks of M standing at least a factor 2 (0.3 decades) above their surroundings
    pk = peaks(sw.nandness, min_prominence=args.peak_prominence, log=True)
    write_csv(out / "sweep.csv", ["omega", *(f"G{c}" for c in CASES), "fitness", "nandness", "nandness_peak"],
              [[w, *g, f, M, int(i in pk)] for i, (w, g, f, M) in
               enumerate(zip(sw.omegas, sw.gains, sw.fitness, sw.nandness))])
    rows = [{"omega": float(w), "gains": dict(zip(CASES, map(float, g))), "nandness": float(M), "fitness": float(f)}
            for w, g, f, M in zip(sw.omegas, sw.gains, sw.fitness, sw.nandness)]
    write_json(out / "sweep.json", {"material": m.to_dict(), "model": model.to_dict(), "engine": args.engine,
                                    "rows": rows, "nandness_peaks": [float(sw.omegas[i]) for i in pk]})
    fig_path = None
    if not args.no_figure:
        from granwork.figures import analysis as figures
        fig_path = figures.save(figures.plot_sweep(sw, m, pk, m.omega or model.omega), out, "sweep", args.format)
    if args.json:
        for r in rows:
            print(json_line(r))
    else:
        best = int(np.nanargmin(sw.fitness))
        print(f"{m.name}: {len(omegas)} omegas {omegas[0]:g}..{omegas[-1]:g}; best F={sw.fitness[best]:.2f} at "
              f"omega={sw.omegas[best]:g}; NAND-ness peaks at omega = "
              + ", ".join(f"{sw.omegas[i]:g}" for i in pk))
        print(f"wrote {out}: sweep.csv sweep.json" + (f" {fig_path.name}" if fig_path else ""))
    return 0
