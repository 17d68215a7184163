"""python folds.py SEED N: the materials of bench.speed.random_materials(N, default_rng(SEED)) with a
linear opening ratio >= 1.2 (as truths.py) whose default evaluation's harmonic balance needed a
rescue (a case's first Newton failed: harmonic._pseudo_transient, then harmonic._rescue where that fails;
before 2026-12-22 also a superposed start, since removed):
index, ratio, CPU ms, driven runs, and per attempt (kind, case, converged[, restarted]). The 12 of
SEED 9012, N 3000 are truths.py's set fold9012."""
import sys, time
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py), as the command line has
import numpy as np
import granwork.linear.harmonic as harmonic
import granwork.linear.orbit as orbit
from granwork.bench import speed as bench
from granwork.evaluation import evaluate, make_engine
from granwork.linear.engine import LinearEngine
from granwork.system.model import model_for

seed, N = int(sys.argv[1]), int(sys.argv[2])
rec = []
_ptc, _res = harmonic._pseudo_transient, harmonic._rescue


def ptc(sys_, amps, omegas, cs, tol, cases):
    r = _ptc(sys_, amps, omegas, cs, tol, cases)
    rec.extend(("pseudo-transient", ci, o.converged) for ci, o in zip(cases, r))
    return r


def rescue(*a, **k):
    r = _res(*a, **k)
    rec.append(("rescue", a[6], r.converged, r.restarted))
    return r


harmonic._pseudo_transient, harmonic._rescue = ptc, rescue
eng, lin = make_engine("lammps"), LinearEngine()
model = model_for("accurate")
OM = [10.0, 20.0]
for i, m in enumerate(bench.random_materials(N, np.random.default_rng(seed))):
    pm = model_for("published")
    run = lin.drive(m, pm, lin.relax(m, pm), tuple(("00", w) for w in OM) + tuple((c, w) for w in OM for c in ("01", "10", "11")),
                    [m.output_index])
    ratio = max(run.meta["opening_ratio"].values())
    if ratio < 1.2:
        continue
    orbit._CACHE.clear(); orbit._RATIOS.clear(); harmonic._PACKINGS.clear(); rec.clear()
    c0 = time.process_time()
    ev = evaluate(m, model, OM, eng)
    if rec:
        print(i, f"ratio {ratio:.2f} cpu {1e3 * (time.process_time() - c0):.0f} ms passes {ev.passes}", rec, flush=True)
