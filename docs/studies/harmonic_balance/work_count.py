"""Deterministic work of the orbit start (orbit.initial_states of the full scene + orbit.correction, opening) of the
installed code: force/tangent configurations evaluated (with tangents, forces alone), GMRES products (one per case and
Krylov iteration; main's shared GMRES: its matvecs times the cases), Newton steps (case-steps, step_cases' included).
python work_count.py study (held + tune, omega 10 and 20) | pop (bench.speed.random_materials seed 0, 50, omega 10)"""
import sys, os, json
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py), as the command line has
import numpy as np
import granwork.linear.harmonic as hb
cnt = {"tangent_configs": 0, "force_configs": 0, "products": 0, "case_steps": 0}
_at = hb._Forces.at
def at(self, q, keep=None, hessian=True):
    cnt["tangent_configs" if hessian else "force_configs"] += len(q)
    return _at(self, q, keep, hessian) if hessian is not True else _at(self, q, keep)
hb._Forces.at = at
B = [0]
_st = hb._System.steps
def st(self, states, *a, **k):
    cnt["case_steps"] += len(states); B[0] = len(states); return _st(self, states, *a, **k)
hb._System.steps = st
if hasattr(hb, "gmres_cases"):
    _g = hb.gmres_cases
    def g(apply, pre, b, rtol, **kw):
        def ap(i, V):
            cnt["products"] += len(i); return apply(i, V)
        return _g(ap, pre, b, rtol, **kw)
    hb.gmres_cases = g
else:  # main's code: one scipy GMRES on the block-diagonal system of all cases
    import scipy.sparse.linalg as sla
    _g = sla.gmres
    def g(A, b, **kw):
        n = [0]
        mv = A.matvec
        A2 = sla.LinearOperator(A.shape, matvec=lambda v: (n.__setitem__(0, n[0] + 1), mv(v))[1], dtype=float)
        r = _g(A2, b, **kw); cnt["products"] += n[0] * B[0]; return r
    hb.scipy.sparse.linalg.gmres = g
from granwork.system.material import from_dict
from granwork.system.model import model_for
from granwork.system.drive import full_scene
from granwork.linear.engine import LinearEngine
from granwork.bench import speed as bench
import granwork.linear.orbit as orbit
db = json.load(open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "truths.json")))
OM = [10.0, 20.0] if sys.argv[1] != "pop" else [10.0]
mats = ([from_dict(r["material"]) for r in db["held"] + db["tune"]] if sys.argv[1] != "pop"
        else bench.random_materials(50, np.random.default_rng(0)))
model = model_for("accurate", orbit_start="opening"); lin = LinearEngine()
for m in mats:
    p = lin.relax(m, model).relaxed; orbit._CACHE.clear()
    orbit.initial_states(m, model, p, full_scene(OM), "opening"); orbit.correction(m, model, p, OM, [m.output_index])
print(sys.argv[1], cnt)
