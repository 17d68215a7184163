"""python same_bits.py SETS OUT.json [OTHER.json]: every material of the truths.json sets SETS at the
default fidelity (omega 10 and 20, orbit caches cleared): its gains, error estimates and driven runs
as exact reprs, written to OUT.json; with OTHER.json (the same from another checkout, run from inside
it as the README's A/B recipe says) the materials whose numbers differ. Branch fold: the force stacks'
anchor changes no bit, the superposed start changes held2 #2 alone."""
import json, os, sys
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py), as the command line has
import numpy as np
import granwork.linear.harmonic as harmonic
import granwork.linear.orbit as orbit
from granwork.evaluation import evaluate, make_engine
from granwork.system.material import from_dict
from granwork.system.model import model_for

db = json.load(open(os.environ.get("TRUTHS", os.path.join(os.path.dirname(os.path.abspath(__file__)), "truths.json"))))
eng = make_engine("lammps")
model = model_for("accurate")
out = {}
for s in sys.argv[1].split(","):
    for i, row in enumerate(db[s]):
        orbit._CACHE.clear(); orbit._RATIOS.clear(); harmonic._PACKINGS.clear()
        ev = evaluate(from_dict(row["material"]), model, [10.0, 20.0], eng)
        out[f"{s}:{i}"] = {"gains": {str(w): [repr(float(x)) for x in np.ravel(g)] for w, g in ev.gains.items()},
                           "estimate": {str(w): repr(float(e)) for w, e in ev.error_estimate.items()},
                           "passes": ev.passes}
json.dump(out, open(sys.argv[2], "w"), indent=0)
if len(sys.argv) > 3:
    other = json.load(open(sys.argv[3]))
    differ = [k for k in out if out[k] != other.get(k)]
    print(f"{len(out)} materials, {len(out) - len(differ)} the same to the bit; differ: {', '.join(differ) or 'none'}")
