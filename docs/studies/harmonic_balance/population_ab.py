"""Population A/B in one process (bench.speed.random_materials seed 0, 50 materials): orbit_start off,
the PREVIOUS checkout's orbit start (opening) and the current one, interleaved; mean ms per material.
python population_ab.py OMEGAS (e.g. 10 or 10,20)"""
import sys, time
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py), as the command line has
import numpy as np
import granwork.linear.orbit as orbit_br
from granwork.system.model import model_for
from granwork.evaluation import evaluate, make_engine

from _previous import orbit_main, use  # the PREVIOUS checkout's orbit modules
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
