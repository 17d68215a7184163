import json, sys, time, numpy as np
exec(open("docs/studies/polish_corner/ls_try.py").read().split("for s in range")[0])
from scipy.optimize import linprog
from granwork.evaluation import evaluate
from granwork.linear.harmonic_engine import HarmonicEngine
he = HarmonicEngine()
def hgains(k):
    ev = evaluate(p.at(k), p.model, p.omegas, he)
    return np.stack([ev.gains[w] for w in p.drives]) if ev.ok else None
def hdescend(k0, steps, trust=1.0):
    k = k0.copy()
    g = hgains(k); r = t - g.ravel(); J = -p.linear_gains(k)[1].reshape(len(t), n); v = np.abs(r).max()
    c = np.concatenate([np.zeros(n), [1.0]]); m = len(t)
    for it in range(steps):
        if trust < 1e-3: break
        a = np.block([[J, -np.ones((m, 1))], [-J, -np.ones((m, 1))]])
        b = np.concatenate([-r, r])
        bounds = [(max(1 - k[i], -trust), min(10 - k[i], trust)) for i in range(n)] + [(0, None)]
        lp = linprog(c, A_ub=a, b_ub=b, bounds=bounds, method="highs")
        if lp.status != 0: break
        pred = v - lp.fun
        if pred <= 1e-12: break
        d = lp.x[:n]; kn = np.clip(k + d, 1, 10)
        gn = hgains(kn)
        if gn is None: trust /= 4; continue
        rn = t - gn.ravel(); vn = np.abs(rn).max(); ratio = (v - vn) / pred
        if ratio > 0.75 and np.abs(d).max() > 0.99 * trust: trust *= 2
        elif ratio <= 0: trust /= 4
        elif ratio < 0.25: trust /= 2
        if vn < v:
            k, r, v = kn, rn, vn; J = -p.linear_gains(k)[1].reshape(len(t), n)
    return k, v, it + 1
d = json.loads(open(sys.argv[1]).read())
k = np.array(d["k"])
t0 = time.perf_counter()
k1, v1, its = hdescend(k, 40)
print(f"from corner: {np.abs(t - hgains(k).ravel()).max():.4f} -> {v1:.4f} in {its} its {time.perf_counter()-t0:.1f}s", flush=True)
for h in range(6):
    k0 = MS.hop(k, 1.0, rng)
    t0 = time.perf_counter()
    kl, vl = MS.descend(p, k0, z, t.reshape(2, 4) * 0 + (hgains(k) - p.linear_gains(k, False)[0]), *box, 300)
    vh = np.abs(t - hgains(kl).ravel()).max()
    k2, v2, its = hdescend(kl, 30)
    print(f"hop {h}: linear+off {vl:.4f} harm {vh:.4f} -> hdescend {v2:.4f} ({its} its) {time.perf_counter()-t0:.1f}s", flush=True)
