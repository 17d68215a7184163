"""Interleaved A/B in one process: the PREVIOUS checkout's orbit/harmonic modules against the installed ones, accurate preset
(orbit_start opening) and orbit_start off, omega 10 and 20 in one evaluation, R repeats, medians per material.
python ab_main.py [R] [sets]"""
import os, sys, time
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py), as the command line has
import numpy as np
from granwork.system.material import from_dict
from granwork.evaluation import evaluate

from _previous import use, whole_evaluations  # the PREVIOUS checkout's orbit modules
R = int(sys.argv[1]) if len(sys.argv) > 1 else 3
sets = sys.argv[2].split(",") if len(sys.argv) > 2 else ["published", "tune", "held"]
db, OM, eng, V = whole_evaluations()
for s in sets:
    t = {k: [] for k in V}; dg = 0.0
    for row in db[s]:
        m = from_dict(row["material"]); per = {k: [] for k in V}; g = {}
        for _ in range(R):
            for k, (mod, model) in V.items():
                use(mod)
                t0 = time.perf_counter(); ev = evaluate(m, model, OM, eng); per[k].append(time.perf_counter() - t0); g[k] = ev
        dg = max(dg, max(float(np.max(np.abs(g["previous"].gains[w] - g["current"].gains[w]) / np.maximum(np.abs(g["previous"].gains[w]), 0.1))) for w in OM))
        for k in V: t[k].append(np.median(per[k]))
    print(s, " | ".join(f"{k}: mean {1e3*np.mean(v):.0f} max {1e3*np.max(v):.0f} ms" for k, v in t.items()), f"| max |dG|/max(G,0.1) previous-current {dg:.1e}", flush=True)
