"""Interleaved A/B cost per material on the study's sets: accurate with orbit_start off against opening
(and always), omega 10 and 20 in one evaluation, 3 repeats, medians. python ab_cost.py"""
import json, os, time
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py), as the command line has
import numpy as np
import granwork.linear.orbit as orbit
from granwork.system.material import from_dict
from granwork.system.model import model_for
from granwork.evaluation import evaluate, make_engine
db = json.load(open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "truths.json")))
OM = [10.0, 20.0]
eng = make_engine("lammps")
models = {k: model_for("accurate", orbit_start=k) for k in ("off", "opening", "always")}
evaluate(from_dict(db["published"][0]["material"]), models["always"], OM, eng)
for s in ("published", "tune", "held"):
    t = {k: [] for k in models}
    for row in db[s]:
        m = from_dict(row["material"])
        per = {k: [] for k in models}
        for _ in range(3):
            for k, mod in models.items():
                orbit._CACHE.clear()  # each evaluation solves its own orbits
                t0 = time.perf_counter(); evaluate(m, mod, OM, eng); per[k].append(time.perf_counter() - t0)
        for k in models:
            t[k].append(np.median(per[k]))
    print(s, " ".join(f"{k}: mean {1e3*np.mean(v):.0f} max {1e3*np.max(v):.0f} ms" for k, v in t.items()), flush=True)
