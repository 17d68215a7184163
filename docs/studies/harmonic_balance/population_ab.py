"""Population A/B (bench.speed.random_materials seed 0, 50): off / main opening / branch opening, interleaved.
Interleaved A/B in one process: main's orbit/harmonic modules against the branch's, accurate preset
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
from granwork.bench import speed as bench
OM = [float(w) for w in sys.argv[1].split(",")]
mats = bench.random_materials(50, np.random.default_rng(0))
eng = make_engine("lammps")
op, off = model_for("accurate", orbit_start="opening"), model_for("accurate", orbit_start="off")
V = {"off": (orbit_br, off), "previous": (orbit_main, op), "current": (orbit_br, op)}
for mod, model in V.values():
    use(mod); evaluate(mats[0], model, OM, eng)
t = {k: [] for k in V}; dg = 0.0; same = 0
for m in mats:
    g = {}
    for k, (mod, model) in V.items():
        use(mod)
        t0 = time.perf_counter(); g[k] = evaluate(m, model, OM, eng); t[k].append(time.perf_counter() - t0)
    if g["previous"].ok and g["current"].ok:
        d = max(float(np.max(np.abs(g["previous"].gains[w] - g["current"].gains[w]) / np.maximum(np.abs(g["previous"].gains[w]), 1e-300))) for w in OM)
        dg = max(dg, d); same += all(np.array_equal(g["previous"].gains[w], g["current"].gains[w]) for w in OM)
print(f"omegas {OM}: mean ms " + " ".join(f"{k} {1e3*np.mean(v):.1f}" for k, v in t.items()) + " | median " + " ".join(f"{k} {1e3*np.median(v):.1f}" for k, v in t.items())
      + f" | max rel dG previous-current {dg:.1e}; bit-identical materials {same}/50")
