"""Interleaved A/B in one process: main's orbit/harmonic modules against the branch's, accurate preset
(orbit_start opening) and orbit_start off, omega 10 and 20 in one evaluation, R repeats, medians per material.
python ab_main.py [R] [sets]"""
import json, sys, time
import numpy as np
import granwork.linear.orbit as orbit_br
from granwork.system.material import from_dict
from granwork.system.model import model_for
from granwork.evaluation import evaluate, make_engine

from _previous import orbit_main, use  # the PREVIOUS checkout's orbit modules
R = int(sys.argv[1]) if len(sys.argv) > 1 else 3
sets = sys.argv[2].split(",") if len(sys.argv) > 2 else ["published", "tune", "held"]
db = json.load(open("docs/studies/harmonic_balance/truths.json"))
OM = [10.0, 20.0]
eng = make_engine("lammps")
op, off = model_for("accurate", orbit_start="opening"), model_for("accurate", orbit_start="off")
V = {"off": (orbit_br, off), "previous": (orbit_main, op), "current": (orbit_br, op)}
m0 = from_dict(db["published"][0]["material"])
for mod, model in V.values():
    use(mod); evaluate(m0, model, OM, eng)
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
