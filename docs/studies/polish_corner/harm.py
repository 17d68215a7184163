import json, sys, time, numpy as np
exec(open("docs/studies/polish_corner/ls_try.py").read().split("for s in range")[0])
from granwork.evaluation import evaluate
from granwork.linear.harmonic_engine import HarmonicEngine
he = HarmonicEngine()
d = json.loads(open(sys.argv[1]).read())
k = np.array(d["k"])
for kk in [k, k + rng.normal(0, 0.5, n).clip(-k + 1, 10 - k)]:
    t0 = time.perf_counter(); md = p.md_gains(kk); t1 = time.perf_counter()
    ev = evaluate(p.at(kk), p.model, p.omegas, he); t2 = time.perf_counter()
    hg = np.stack([ev.gains[w] for w in p.drives])
    lin = p.linear_gains(kk, False)[0]
    print(f"md {t1-t0:.2f}s harm {t2-t1:.2f}s |h-md| {np.abs(hg-md).max():.4f} |lin-md| {np.abs(lin-md).max():.4f}")
