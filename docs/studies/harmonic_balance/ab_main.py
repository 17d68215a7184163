"""Interleaved A/B in one process: main's orbit/harmonic modules against the branch's, accurate preset
(orbit_start opening) and orbit_start off, omega 10 and 20 in one evaluation, R repeats, medians per material.
python ab_main.py [R] [sets]"""
import importlib.util, json, os, sys, time
import numpy as np
import granwork.linear as gl
import granwork.linear.orbit as orbit_br
import granwork.md.engine as mde
from granwork.system.material import from_dict
from granwork.system.model import model_for
from granwork.evaluation import evaluate, make_engine

PREV = os.environ.get("PREVIOUS") or sys.exit("set PREVIOUS to a checkout of the code to compare against (its granwork/linear/orbit.py and harmonic.py)")
def load(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec); sys.modules[name] = mod; spec.loader.exec_module(mod); return mod
hb_main = load("hb_main", os.path.join(PREV, "granwork/linear/harmonic.py"))
src = open(os.path.join(PREV, "granwork/linear/orbit.py")).read().replace("from granwork.linear import discrete, harmonic, packing as linear",
                                                                 "from granwork.linear import discrete, packing as linear\nimport hb_main as harmonic")
orbit_main = type(sys)("orbit_main"); sys.modules["orbit_main"] = orbit_main; exec(compile(src, "orbit_main", "exec"), orbit_main.__dict__)
def use(mod):
    gl.orbit = mod; mde.orbit = mod; mod._CACHE.clear()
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
