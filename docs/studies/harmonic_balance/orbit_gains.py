"""HB study on the cached truths: python eval.py KIND [sets]
KIND hb: harmonic-balance gains (continuous) vs truth, H in 4 8 12
KIND md: MD accurate with today's start vs the orbit start (settles 2, 4, 8)"""
import json, sys, time
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py), as the command line has
import numpy as np
from granwork.system.material import from_dict
from granwork.system.model import model_for
from granwork.linear.engine import LinearEngine
from granwork.linear import orbit
from granwork.md.engine import LammpsEngine
from granwork.evaluation import evaluate
from granwork.bench.accuracy import error

db = json.load(open(__import__("os").environ.get("TRUTHS", __import__("os").path.join(__import__("os").path.dirname(__import__("os").path.abspath(__file__)), "truths.json"))))
kind = sys.argv[1]
sets = sys.argv[2].split(",") if len(sys.argv) > 2 else ["published", "tune", "held"]
OM = [10.0, 20.0]
out = {}
if kind == "hb":
    lin = LinearEngine()
    for H in (4, 8, 12):
        for s in sets:
            errs, secs, bad = [], [], 0
            for row in db[s]:
                m = from_dict(row["material"]); model = model_for("accurate")
                pos = lin.relax(m, model).relaxed
                t0 = time.perf_counter()
                g, ok = orbit.gains(m, model, pos, OM, H)
                secs.append(time.perf_counter() - t0)
                bad += not ok
                errs.append(max(error(g[w], np.array(row["truth"][str(w)])) for w in OM))
            print(f"HB H={H:2d} {s:9s} n={len(errs)} worst {max(errs):.2e} median {np.median(errs):.2e} "
                  f"per-material {np.round(errs, 5).tolist()} unconverged {bad} ms/material median {1e3*np.median(secs):.0f} max {1e3*max(secs):.0f}", flush=True)
else:
    eng = LammpsEngine()
    variants = [("today", {}), ("orbit s4", {"orbit_start": "always"}),
                ("orbit s2", {"orbit_start": "always", "settle": 2.0}), ("orbit s8", {"orbit_start": "always", "settle": 8.0}),
                ("today s8", {"settle": 8.0})]
    if len(sys.argv) > 3:
        variants = [v for v in variants if v[0] in sys.argv[3].split(",")]
    evaluate(from_dict(db["published"][0]["material"]), model_for("accurate"), OM, eng)  # warm-up
    for name, over in variants:
        for s in sets:
            errs, secs, ests, fails = [], [], [], 0
            for row in db[s]:
                m = from_dict(row["material"])
                model = model_for("accurate", **over)
                t0 = time.perf_counter()
                ev = evaluate(m, model, OM, eng)
                secs.append(time.perf_counter() - t0)
                if not ev.ok:
                    fails += 1; errs.append(np.inf); continue
                errs.append(max(error(ev.gains[w][:, 0] if ev.gains[w].ndim > 1 else ev.gains[w], np.array(row["truth"][str(w)])) for w in OM))
                ests.append(max(ev.error_estimate.values()) if ev.error_estimate else np.nan)
            print(f"MD {name:9s} {s:9s} n={len(errs)} worst {max(errs):.2e} median {np.median(errs):.2e} "
                  f"per-material {np.round(errs, 5).tolist()} failed {fails} ms/material median {1e3*np.median(secs):.0f} mean {1e3*np.mean(secs):.0f} max {1e3*max(secs):.0f}", flush=True)
