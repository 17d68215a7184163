"""Whole evaluations of the study's sets (omega 10 and 20 in one): orbit_start off, the PREVIOUS checkout's opening and the
current opening, interleaved in one process, R repeats; mean and max over materials of each one's median and min wall ms,
and the per-material medians. PREVIOUS=<checkout> python ab_eval.py R held,tune,published"""
import os, sys, time
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py), as the command line has
import numpy as np
from granwork.system.material import from_dict
from granwork.evaluation import evaluate
from _previous import use, whole_evaluations
R = int(sys.argv[1]); sets = sys.argv[2].split(",")
db, OM, eng, V = whole_evaluations()
for s in sets:
    med = {k: [] for k in V}; mn = {k: [] for k in V}
    for row in db[s]:
        m = from_dict(row["material"]); per = {k: [] for k in V}
        for _ in range(R):
            for k, (mod, model) in V.items():
                use(mod); t0 = time.perf_counter(); evaluate(m, model, OM, eng); per[k].append(time.perf_counter() - t0)
        for k in V: med[k].append(np.median(per[k])); mn[k].append(min(per[k]))
    print(s, "median of", R, ": " + " | ".join(f"{k} mean {1e3*np.mean(v):.0f} max {1e3*np.max(v):.0f}" for k, v in med.items()),
          "|| min: " + " | ".join(f"{k} mean {1e3*np.mean(v):.0f} max {1e3*np.max(v):.0f}" for k, v in mn.items()), flush=True)
    print("   per material median ms:", {k: [round(1e3*x) for x in v] for k, v in med.items()}, flush=True)
