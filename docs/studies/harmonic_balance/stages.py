"""python stages.py SET:I[,SET:I...]: where one evaluation of a material (omega 10 and 20, the default
fidelity, orbit caches cleared) spends its CPU time: inclusive CPU ms and calls of the relaxation, the
driven runs (first and rerun, by step and settle), LAMMPS's own command time, the orbit start
(initial_states) and inside it the harmonic balance (solve_cases, its restarts past a fold _jump, the
stability check _checked), the correction (orbit.correction, its continuous step step_cases) and the
error estimate. Inclusive: a line's time contains the lines nested in it."""
import json, os, sys, time
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py), as the command line has
import numpy as np
from collections import defaultdict
import granwork.adaptive as adaptive
import granwork.linear.harmonic as harmonic
import granwork.linear.orbit as orbit
import granwork.md.engine as mdengine
from granwork.evaluation import evaluate, make_engine
from granwork.system.material import from_dict
from granwork.system.model import model_for

db = json.load(open(os.environ.get("TRUTHS", os.path.join(os.path.dirname(os.path.abspath(__file__)), "truths.json"))))
OM = [10.0, 20.0]
T, C = defaultdict(float), defaultdict(int)


def wrap(owner, name, label, detail=None):
    f = getattr(owner, name)

    def timed(*a, **k):
        lab = label if detail is None else label + detail(*a, **k)
        t0 = time.process_time()
        try:
            return f(*a, **k)
        finally:
            T[lab] += time.process_time() - t0
            C[lab] += 1
    setattr(owner, name, timed)


wrap(mdengine.LammpsEngine, "relax", "LAMMPS relaxation")
wrap(mdengine.LammpsEngine, "_commands", "LAMMPS commands (relaxation and driven runs)")
wrap(adaptive, "run_scene", "driven run", lambda e, m, model, scene, *a, **k:
     f" D/{model.dt_ratio:.0f} settle {model.settle or 0:.1f}, {len(scene)} copies")
wrap(orbit, "initial_states", "  orbit start (initial_states)", lambda m, model, *a, **k: f" D/{model.dt_ratio:.0f}")
wrap(harmonic, "solve_cases", "    harmonic balance (solve_cases)", lambda *a, **k: f", {len(np.atleast_2d(a[6]))} cases")
wrap(harmonic, "_jump", "      restarts past a fold (_jump)")
wrap(orbit, "_checked", "    stability check (_checked)")
wrap(orbit, "correction", "orbit correction")
wrap(harmonic, "step_cases", "  continuous step (step_cases)")
wrap(adaptive, "analyse", "linear analysis (adaptive.analyse)")
wrap(adaptive, "case_terms", "error estimate (case_terms)")
eng = make_engine("lammps")
model = model_for("accurate")
evaluate(from_dict(db["published"][0]["material"]), model, OM, eng)  # warm-up
for spec in sys.argv[1].split(","):
    s, i = spec.split(":")
    orbit._CACHE.clear(); orbit._RATIOS.clear(); harmonic._PACKINGS.clear()
    T.clear(); C.clear()
    c0 = time.process_time()
    ev = evaluate(from_dict(db[s][int(i)]["material"]), model, OM, eng)
    print(f"== {s} #{i}: {1e3 * (time.process_time() - c0):.0f} ms CPU, {ev.passes} driven run(s)")
    for k in sorted(T, key=lambda k: -T[k]):
        print(f"   {1e3 * T[k]:7.1f} ms  x{C[k]:<3d} {k}")
