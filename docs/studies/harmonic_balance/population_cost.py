"""A/B interleaved: mean cost per material of a random population (bench.speed.random_materials seed 0, 50),
accurate with orbit_start off / opening, omegas given; and how many copies start on the orbit."""
import sys, time
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py), as the command line has
import numpy as np
from granwork.bench import speed as bench
from granwork.system.model import model_for
from granwork.evaluation import evaluate, make_engine
from granwork.system.drive import full_scene
OM = [float(w) for w in sys.argv[1].split(",")]
mats = bench.random_materials(50, np.random.default_rng(0))
eng = make_engine("lammps")
models = {"off": model_for("accurate", orbit_start="off"), "opening": model_for("accurate", orbit_start="opening")}
for mod in models.values():
    evaluate(mats[0], mod, OM, eng)
t = {k: [] for k in models}
diff = []
for m in mats:
    g = {}
    for k, mod in models.items():
        t0 = time.perf_counter(); ev = evaluate(m, mod, OM, eng); t[k].append(time.perf_counter() - t0); g[k] = ev
    diff.append(max(float(np.max(np.abs(g["off"].gains[w] - g["opening"].gains[w]))) for w in OM) if g["off"].ok and g["opening"].ok else np.nan)
import granwork.linear.orbit as o
from granwork.linear.engine import LinearEngine
lin = LinearEngine(); n_orbit = 0; n_mat = 0
for m in mats:
    pos = lin.relax(m, models["opening"]).relaxed
    f = o.on_orbit(m, models["opening"], pos, full_scene(OM), "opening"); n_orbit += sum(f); n_mat += any(f)
print(f"omegas {OM}: mean ms off {1e3*np.mean(t['off']):.1f} opening {1e3*np.mean(t['opening']):.1f} "
      f"(median {1e3*np.median(t['off']):.1f} / {1e3*np.median(t['opening']):.1f}); materials with an orbit copy {n_mat}/50, "
      f"copies {n_orbit}/{50*4*len(OM)}; identical gains where no orbit copy: {sum(1 for d in diff if d == 0)}/50")
