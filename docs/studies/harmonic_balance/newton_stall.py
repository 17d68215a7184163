"""python newton_stall.py SETS: every harmonic-balance Newton attempt of one default evaluation per
material (omega 10 and 20, orbit caches cleared): its residual after each step, converged or not,
and CPU. SETS: truths.json sets and popSEED:N (bench.speed.random_materials(N, default_rng(SEED))).
Prints per set and outcome the attempts, the most steps, and the largest residual ratio over three
steps err[k] / err[k-3] (the stall rule, harmonic.STALL_STEPS / STALL_FALL); then every attempt that
failed. Run with STALL_FALL=inf in the environment to see the attempts without the stall rule."""
import json, os, sys, time
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py), as the command line has
import numpy as np
from collections import defaultdict
import granwork.linear.harmonic as harmonic
import granwork.linear.orbit as orbit
from granwork.bench import speed as bench
from granwork.evaluation import evaluate, make_engine
from granwork.system.material import from_dict
from granwork.system.model import model_for

if "STALL_FALL" in os.environ:
    harmonic.STALL_FALL = float(os.environ["STALL_FALL"])
db = json.load(open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "truths.json")))
LOG, where = [], {}
_newton = harmonic._System.newton


def newton(self, amps, omegas, cs, tol, maxiter, starts=None, P=None):
    # the residual after each step, per case, read from Orbit.residual step by step: run the
    # attempt one step at a time is not possible, so record size() calls in step order
    rec = []
    size = self.size
    self.size = lambda R, DX, t: rec.append(size(R, DX, t)) or rec[-1]
    c0 = time.process_time()
    out = _newton(self, amps, omegas, cs, tol, maxiter, starts, P)
    cpu = time.process_time() - c0
    del self.size
    # per step: one size() per active case before the step, one after; a case leaves once done
    # or stalled (the rule's own test, replayed)
    active, hist, i = list(range(len(out))), {c: [] for c in range(len(out))}, 0
    while active and i < len(rec):
        i += len(active)
        errs, i = rec[i:i + len(active)], i + len(active)
        for c, e in zip(active, errs):
            hist[c].append(e)
        active = [c for c, e in zip(active, errs) if not e < tol and not (
            len(hist[c]) > harmonic.STALL_STEPS and e > harmonic.STALL_FALL * hist[c][-1 - harmonic.STALL_STEPS])]
    for c, o in enumerate(out):
        LOG.append(dict(where=dict(where), caller=sys._getframe(1).f_code.co_name, omega=float(omegas[c]),
                        converged=bool(o.converged), hist=hist[c], cpu=cpu / len(out)))
    return out


harmonic._System.newton = newton
eng = make_engine("lammps")
model = model_for("accurate")
for s in sys.argv[1].split(","):
    if s.startswith("pop"):
        seed, n = map(int, s[3:].split(":"))
        mats = bench.random_materials(n, np.random.default_rng(seed))
    else:
        mats = [from_dict(row["material"]) for row in db[s]]
    for i, m in enumerate(mats):
        orbit._CACHE.clear(); orbit._RATIOS.clear(); harmonic._PACKINGS.clear()
        where.update(set=s, i=i)
        evaluate(m, model, [10.0, 20.0], eng)


def ratio3(h):
    return max([h[k] / h[k - 3] for k in range(3, len(h))] or [0.0])


groups = defaultdict(list)
for d in LOG:
    groups[(d["where"]["set"], d["converged"])].append(d)
for (s, ok), v in sorted(groups.items()):
    print(f"{s:10s} {'converged' if ok else 'failed':9s} attempts {len(v):4d}  most steps {max(len(d['hist']) for d in v):2d}  "
          f"largest err[k]/err[k-3] {max(ratio3(d['hist']) for d in v):.3f}  CPU {sum(d['cpu'] for d in v):.2f} s")
for d in LOG:
    if not d["converged"]:
        print(d["where"], d["caller"], d["omega"], len(d["hist"]), " ".join(f"{x:.1e}" for x in d["hist"]))
