"""granwork map: every particle other than the source and the inputs taken as the output; its
gains, fitness F and NAND-ness drawn on the packing (the paper's Figs. 8 and 12). All particles
are recorded in one set of four runs per frequency."""
from __future__ import annotations

import argparse
import sys

from granwork.analysis.common import (material_and_model, add_output_options, json_line, output_dir,
                               write_csv, write_json)
from granwork.analysis.particle_map import particle_map
from granwork.md.engine import SimulationFailed
from granwork.errors import InputError
from granwork.evaluation import make_engine
from granwork.system.model import validate
from granwork.measure.score import CASES
from granwork.commands.common import add_model_options, positive_float

EXAMPLES = """examples:
  granwork map best.json --out figs/                     # at the material's omega (default 10)
  granwork map poly.json --omegas 10 20 --out figs/      # fill: omega 10, rim: omega 20 (Fig. 12)
  granwork map best.json --engine linear --json --out figs/

writes: map.csv (omega, particle, G00..G11, fitness, nandness), map.json, map.png
--json rows: {"particle": i, "gains": {...}, "fitness": F, "nandness": M} (+ "omega" with two omegas)"""


def add_parser(sub):
    p = sub.add_parser("map", help="gains, F and NAND-ness of every particle as the output (Figs. 8, 12)",
                       description=__doc__, epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("material", help="material JSON (one material)")
    p.add_argument("--omegas", type=positive_float("--omegas"), nargs="+", metavar="W",
                   help="one or two angular frequencies (default: the material's, or 10)")
    add_output_options(p)
    add_model_options(p, omega=False)
    return p


def run(args) -> int:
    m, model = material_and_model(args)
    omegas = [float(w) for w in (args.omegas or [m.omega or model.omega])]
    if len(omegas) > 2:
        raise InputError("--omegas", f"takes one or two frequencies (fill and rim of the map), got {len(omegas)}")
    if len(set(omegas)) != len(omegas):
        raise InputError("--omegas", f"must differ, got {omegas}")
    validate(model, m.lattice, omegas)
    out = output_dir(args.out)
    engine = make_engine(args.engine)
    try:
        pm = particle_map(m, model, omegas, engine)
    except SimulationFailed as err:
        print(f"granwork map: simulation failed: {err}", file=sys.stderr)
        return 1
    rows = []
    for w in omegas:
        for k, i in enumerate(pm.particles):
            r = {"particle": int(i), "gains": dict(zip(CASES, map(float, pm.gains[w][k]))),
                 "fitness": float(pm.fitness[w][k]), "nandness": float(pm.nandness[w][k])}
            if len(omegas) > 1:
                r = {"omega": w} | r
            rows.append(r)
    write_csv(out / "map.csv", ["omega", "particle", *(f"G{c}" for c in CASES), "fitness", "nandness"],
              [[w, int(i), *pm.gains[w][k], pm.fitness[w][k], pm.nandness[w][k]]
               for w in omegas for k, i in enumerate(pm.particles)])
    write_json(out / "map.json", {"material": m.to_dict(), "model": model.to_dict(), "engine": args.engine,
                                  "omegas": omegas, "excluded": [m.source_index, m.input1, m.input2],
                                  "best": {str(w): pm.best(w) for w in omegas}, "rows": rows})
    fig_path = None
    if not args.no_figure:
        from granwork.figures import analysis as figures
        fig_path = figures.save(figures.plot_map(pm, m), out, "map", args.format)
    if args.json:
        for r in rows:
            print(json_line(r))
    else:
        for w in omegas:
            b = pm.best(w)
            k = list(pm.particles).index(b)
            print(f"{m.name}: omega={w:g}: best output particle {b} (F={pm.fitness[w][k]:.2f}); "
                  f"{len(pm.particles)} particles mapped")
        print(f"wrote {out}: map.csv map.json" + (f" {fig_path.name}" if fig_path else ""))
    return 0
