"""python eval2.py [variants]: each variant on the cached truths (published, tune, held), omega 10 and 20 in one
evaluate call per material; worst error, estimate bounds / within 10x, ms per material."""
import json, sys, time, os
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py), as the command line has
import numpy as np
from granwork.system.material import from_dict
from granwork.system.model import model_for
from granwork.evaluation import evaluate, make_engine
from granwork.bench.accuracy import error
db = json.load(open(os.environ.get("TRUTHS", os.path.join(os.path.dirname(os.path.abspath(__file__)), "truths.json"))))
OM = [10.0, 20.0]
V = {"accurate": ("lammps", {"orbit_start": "off"}), "orbit-opening": ("lammps", {"orbit_start": "opening"}),
     "orbit-always": ("lammps", {"orbit_start": "always"}),
     "orbit-opening-s2": ("lammps", {"orbit_start": "opening", "settle": 2.0}),
     "orbit-opening-s8": ("lammps", {"orbit_start": "opening", "settle": 8.0}),
     "orbit-always-s2": ("lammps", {"orbit_start": "always", "settle": 2.0}), "harmonic": ("harmonic", {}), "linear": ("linear", {}),
     "adaptive": ("lammps", {"fidelity": "adaptive", "orbit_start": "off"}), "adaptive-orbit": ("lammps", {"fidelity": "adaptive", "orbit_start": "opening"})}
import granwork.linear.orbit as _o
if os.environ.get("START_H"): _o.START_HARMONICS = int(os.environ["START_H"])
if os.environ.get("THR"): _o.OPENING_THRESHOLD = float(os.environ["THR"])
names = sys.argv[1].split(",") if len(sys.argv) > 1 else list(V)
engines = {}
for name in names:
    ename, over = V[name]
    over = dict(over); fid = over.pop("fidelity", "accurate")
    eng = engines.setdefault(ename, make_engine(ename))
    evaluate(from_dict(db["published"][0]["material"]), model_for(fid, **over), OM, eng)  # warm-up
    for s in ("published", "tune", "held"):
        errs, secs, bound, tight, fails = [], [], [], [], []
        for row in db[s]:
            m = from_dict(row["material"])
            t0 = time.perf_counter()
            ev = evaluate(m, model_for(fid, **over), OM, eng)
            secs.append(time.perf_counter() - t0)
            if not ev.ok:
                fails.append(ev.reason); errs.append(np.inf); continue
            e = 0.0
            for w in OM:
                g_ = ev.gains[w]; ew = error(g_[:, 0] if g_.ndim > 1 else g_, np.array(row["truth"][str(w)]))
                est = ev.error_estimate[w]
                bound.append(est >= ew); tight.append(est <= max(10 * ew, 1e-3)); e = max(e, ew)
            errs.append(e)
        print(f"{name:14s} {s:9s} n={len(errs)} worst {max(errs):.2e} median {np.median(errs):.2e} bounds {np.mean(bound):.0%} "
              f"within10x {np.mean(tight):.0%} ms mean {1e3*np.mean(secs):.0f} median {1e3*np.median(secs):.0f} max {1e3*max(secs):.0f} "
              f"per-material {[float(f'{x:.1e}') for x in errs]} failed {fails}", flush=True)
