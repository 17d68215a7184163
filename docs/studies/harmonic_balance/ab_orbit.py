"""Interleaved A/B of the orbit start's own work (no LAMMPS): orbit.initial_states(full scene, opening) +
orbit.correction, main's modules against the branch's, per material of the truths sets; medians of R."""
import json, sys, time
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py), as the command line has
import numpy as np
import granwork.linear.orbit as orbit_br
from granwork.linear.engine import LinearEngine
from granwork.system.material import from_dict
from granwork.system.model import model_for
from granwork.system.drive import full_scene
from _previous import orbit_main  # the PREVIOUS checkout's orbit modules
R = int(sys.argv[1]) if len(sys.argv) > 1 else 5
db = json.load(open("docs/studies/harmonic_balance/truths.json"))
OM = [10.0, 20.0]
model = model_for("accurate", orbit_start="opening")
lin = LinearEngine()
V = {"previous": orbit_main, "current": orbit_br}
for s in ("published", "tune", "held"):
    t = {k: [] for k in V}; tc = {k: [] for k in V}; dc = 0.0
    for row in db[s]:
        m = from_dict(row["material"]); pos = lin.relax(m, model).relaxed; per = {k: [] for k in V}; pc = {k: [] for k in V}; res = {}
        for _ in range(R):
            for k, mod in V.items():
                mod._CACHE.clear()
                t0 = time.perf_counter(); c0 = time.process_time()
                st, on = mod.initial_states(m, model, pos, full_scene(OM), "opening")
                corr = mod.correction(m, model, pos, OM, [m.output_index])[0]
                per[k].append(time.perf_counter() - t0); pc[k].append(time.process_time() - c0); res[k] = (st, on, corr)
        assert res["previous"][1] == res["current"][1]
        dc = max(dc, max(float(np.max(np.abs(res["previous"][2][w] - res["current"][2][w]))) for w in OM))
        for k in V: t[k].append(np.median(per[k])); tc[k].append(np.median(pc[k]))
    print(s, " | ".join(f"{k}: mean {1e3*np.mean(v):.1f} max {1e3*np.max(v):.1f} ms" for k, v in t.items()), "| cpu", " ".join(f"{k} {1e3*np.mean(v):.1f}/{1e3*np.max(v):.1f}" for k, v in tc.items()), f"| max |d correction| {dc:.1e}", flush=True)
