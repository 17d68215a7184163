"""granwork modes: the normal-mode spectrum of the relaxed packing and its largest gap.

The dynamical matrix comes from the analytic Hessian (granwork.linear.packing, default) or from LAMMPS's
PHONON dynamical_matrix (--source lammps), or both (--source both: the two are compared and
their largest frequency difference printed)."""
from __future__ import annotations

import argparse
import sys

import numpy as np

from granwork.analysis.common import (material_model_omega, add_output_options, drive_omega, json_line, output_dir, write_csv, write_json)
from granwork.analysis.modes import modes
from granwork.md.engine import SimulationFailed
from granwork.errors import InputError
from granwork.evaluation import make_engine
from granwork.commands.common import add_model_options

EXAMPLES = """examples:
  granwork modes best.json --out figs/
  granwork modes best.json --source both --out figs/ --json      # analytic vs LAMMPS
  granwork modes best.json --hold-ports --out figs/              # source and inputs held

writes: modes.csv (index, omega per source), modes.json (gap, sources, difference), modes.png"""


def add_parser(sub):
    p = sub.add_parser("modes", help="normal-mode spectrum of the relaxed packing, largest gap marked",
                       description=__doc__, epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("material", help="material JSON (one material)")
    p.add_argument("--source", default="analytic", choices=["analytic", "lammps", "both"],
                   help="dynamical matrix from the analytic Hessian, LAMMPS dynamical_matrix, or both")
    p.add_argument("--hold-ports", action="store_true",
                   help="remove the DOFs of the source and both inputs (default: every disk free, as published)")
    add_output_options(p)
    add_model_options(p)
    return p


def run(args) -> int:
    m, model, _ = material_model_omega(args)
    sources = ["analytic", "lammps"] if args.source == "both" else [args.source]
    if "lammps" in sources and args.engine != "lammps":
        raise InputError("--source", "lammps needs --engine lammps (the LAMMPS relaxed state)")
    out = output_dir(args.out)
    engine = make_engine(args.engine)
    held = (m.source_index, m.input1, m.input2) if args.hold_ports else ()
    try:
        spectra = [modes(m, model, engine, s, held) for s in sources]
    except SimulationFailed as err:
        print(f"granwork modes: failed: {err}", file=sys.stderr)
        return 1
    lo, hi, idx = spectra[0].gap
    rows = [{"index": k, **{f"omega_{s.source}": float(s.omegas[k]) for s in spectra}}
            for k in range(len(spectra[0].omegas))]
    write_csv(out / "modes.csv", ["index", *(f"omega_{s.source}" for s in spectra)],
              [[r["index"], *(r[f"omega_{s.source}"] for s in spectra)] for r in rows])
    summary = {"sources": sources, "held": list(held), "modes": len(spectra[0].omegas),
               "gap": {"omega_low": lo, "omega_high": hi, "width": hi - lo, "index_low": idx},
               "omega_min": float(spectra[0].omegas[0]), "omega_max": float(spectra[0].omegas[-1])}
    if len(spectra) == 2:
        summary["max_abs_difference"] = float(np.max(np.abs(spectra[0].omegas - spectra[1].omegas)))
    write_json(out / "modes.json", summary | {"material": m.to_dict(), "model": model.to_dict(), "rows": rows})
    fig_path = None
    if not args.no_figure:
        from granwork.figures import analysis as figures
        ws = sorted({drive_omega(args, m, model)})
        fig_path = figures.save(figures.plot_modes(spectra, m, ws), out, "modes", args.format)
    if args.json:
        print(json_line(summary))
    else:
        print(f"{m.name}: {summary['modes']} modes from {', '.join(sources)}; largest gap {lo:.3f} .. {hi:.3f} "
              f"(width {hi - lo:.3f})" + (f"; analytic vs LAMMPS max |d omega| = {summary['max_abs_difference']:.2e}"
                                          if len(spectra) == 2 else ""))
        print(f"wrote {out}: modes.csv modes.json" + (f" {fig_path.name}" if fig_path else ""))
    return 0
