"""python harmonic_engine_check.py SET,...: --engine harmonic on every material of the sets against its truth: the
cases whose estimate is below the error, and the materials refused (with the reason)."""
import json, os, sys
import granwork  # noqa
import numpy as np
from granwork.system.material import from_dict
from granwork.system.model import model_for
from granwork.evaluation import evaluate, make_engine
db = json.load(open(os.path.join(os.path.dirname(os.path.abspath(__file__)), 'truths.json')))
eng = make_engine("harmonic"); model = model_for("accurate")
bad = 0; n = 0; fails = 0
for S in sys.argv[1].split(","):
    for i, r in enumerate(db[S]):
        ev = evaluate(from_dict(r["material"]), model, [10.0, 20.0], eng)
        if not ev.ok:
            fails += 1; print(S, i, "failed:", ev.reason); continue
        for w in (10.0, 20.0):
            t = np.array(r["truth"][str(w)]); e = float(np.max(np.abs(ev.gains[w] - t) / np.maximum(t, 0.1))); est = ev.error_estimate[w]
            n += 1
            if e > est: bad += 1; print(S, i, w, f"err {e:.2e} est {est:.2e} NOT BOUNDED")
print("cases", n, "unbounded", bad, "failed materials", fails)
