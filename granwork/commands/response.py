"""granwork response: input and output signals of the four input cases, their spectra and gains,
and a drawing of the packing (the paper's Figs. 5 and 6)."""
from __future__ import annotations

import argparse
import sys


from granwork.analysis.common import (material_model_omega, add_output_options, json_line, output_dir, write_csv, write_json)
from granwork.analysis.response import PORT_NAMES, response
from granwork.md.engine import SimulationFailed
from granwork.evaluation import make_engine
from granwork.measure.score import CASES
from granwork.commands.common import add_model_options

EXAMPLES = """examples:
  granwork response best.json --out figs/
  granwork response best.json --omega 20 --out figs/ --format pdf
  granwork response best.json --engine linear --out figs/ --json

writes: response_signals.csv (t, case, source, input1, input2, output: x - x_relaxed every step),
        response_spectra.csv (omega, case, |X|/n of the four signals over the recorded window),
        response.json (gains, fitness, NAND-ness), response.png and packing.png"""


def add_parser(sub):
    p = sub.add_parser("response", help="signals, spectra and gains of the four input cases (Figs. 5, 6)",
                       description=__doc__, epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("material", help="material JSON (one material)")
    add_output_options(p)
    add_model_options(p)
    return p


def run(args) -> int:
    m, model, w = material_model_omega(args)
    out = output_dir(args.out)
    engine = make_engine(args.engine)
    try:
        res = response(m, model, w, engine)
    except SimulationFailed as err:
        print(f"granwork response: simulation failed: {err}", file=sys.stderr)
        return 1
    rows = []
    for c in CASES:
        sig = res.signals[c]
        rows += [[float(t), c, *map(float, sig[:, k])] for k, t in enumerate(res.t)]
    write_csv(out / "response_signals.csv", ["t", "case", *PORT_NAMES], rows)
    spec = [[float(f), c, *map(float, res.spectra[c][:, k])] for c in CASES for k, f in enumerate(res.freq)]
    write_csv(out / "response_spectra.csv", ["omega", "case", *PORT_NAMES], spec)
    rec = {"omega": w, "engine": res.engine, "gains": dict(zip(CASES, res.gains)), "fitness": res.fitness,
           "nandness": res.nandness, "dt": res.dt, "steps": len(res.t), "record_start": res.start,
           "ports": {"source": m.source_index, "input1": m.input1, "input2": m.input2, "output": m.output_index}}
    write_json(out / "response.json", rec | {"material": m.to_dict(), "model": model.to_dict()})
    figs = []
    if not args.no_figure:
        from granwork.figures import analysis as figures
        figs.append(figures.save(figures.plot_response(res, m), out, "response", args.format))
        with figures.style():
            import matplotlib.pyplot as plt
            fig, ax = plt.subplots(figsize=(6.5, 6.2))
            figures.draw_packing(ax, m, res.relaxed, show_index=True,
                                 title=f"{m.name}: relaxed packing, shade = stiffness")
        figs.append(figures.save(fig, out, "packing", args.format))
    if args.json:
        print(json_line(rec))
    else:
        g = "  ".join(f"G{c}={v:.4f}" for c, v in zip(CASES, res.gains))
        print(f"{m.name}: omega={w:g}  {g}  F={res.fitness:.2f}  M={res.nandness:.4g}")
        print(f"wrote {out}: response_signals.csv response_spectra.csv response.json "
              + " ".join(p.name for p in figs))
    return 0
