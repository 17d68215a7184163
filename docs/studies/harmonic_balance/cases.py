"""python cases.py [sets]: every case (material, omega 10 and 20) of the cached truths at the default
fidelity, one evaluation per material with the orbit caches cleared (so each pays its own harmonic
balance): its worst gain error against the truth, its error estimate, B where the estimate bounds the
error and T where it is within 10x of it (or 1e-3), CPU ms per material; then per set the counts,
the worst error and the CPU ms (mean / max), and over the held-out sets (all but tune) the share
bounded, within 10x, and both. FIDELITY (a preset, default accurate) and ENGINE (default lammps) choose
what is scored. Sets default to published,tune,held,held2,held3,held4,held5,held6,held7 (fold9012 on request)."""
import json, os, sys, time
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py), as the command line has
import numpy as np
import granwork.linear.harmonic as harmonic
import granwork.linear.orbit as orbit
from granwork.bench.accuracy import error
from granwork.evaluation import evaluate, make_engine
from granwork.system.material import from_dict
from granwork.system.model import model_for

db = json.load(open(os.environ.get("TRUTHS", os.path.join(os.path.dirname(os.path.abspath(__file__)), "truths.json"))))
OM = [10.0, 20.0]
eng = make_engine(os.environ.get("ENGINE", "lammps"))  # ENGINE=linear: the linear engine on the same cases
model = model_for(os.environ.get("FIDELITY", "accurate"))
sets = sys.argv[1].split(",") if len(sys.argv) > 1 else ["published", "tune", "held", "held2", "held3", "held4", "held5", "held6", "held7"]
evaluate(from_dict(db["published"][0]["material"]), model, OM, eng)  # warm-up
held = np.zeros(4, int)
for s in sets:
    n = bound = tight = both = 0
    worst, cpu = 0.0, []
    for i, row in enumerate(db[s]):
        orbit._CACHE.clear(); orbit._RATIOS.clear(); harmonic._PACKINGS.clear()
        c0 = time.process_time()
        ev = evaluate(from_dict(row["material"]), model, OM, eng)
        cpu.append(time.process_time() - c0)
        out = []
        for w in OM:
            g = ev.gains[w]
            e = error(g[:, 0] if g.ndim > 1 else g, np.array(row["truth"][str(w)]))
            est = ev.error_estimate[w]
            b, t = est >= e, est <= max(10 * e, 1e-3)
            n += 1; bound += b; tight += t; both += b and t; worst = max(worst, e)
            out.append(f"w{w:.0f} err {e:.2e} est {est:.2e} {'B' if b else '-'}{'T' if t else '-'}")
        print(f"{s:9s} {i} cpu {1e3 * cpu[-1]:4.0f} ms | " + " | ".join(out), flush=True)
    print(f"== {s}: cases {n} bounds {bound} within10x {tight} both {both} worst {worst:.2e} "
          f"cpu ms mean {1e3 * np.mean(cpu):.0f} max {1e3 * np.max(cpu):.0f}", flush=True)
    if s != "tune":
        held += (n, bound, tight, both)
if held[0]:
    print(f"== held out ({held[0]} cases): bounds {held[1] / held[0]:.0%} within10x {held[2] / held[0]:.0%} "
          f"both {held[3] / held[0]:.0%}")
