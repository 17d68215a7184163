import json, sys, time, numpy as np
src = open("docs/studies/polish_corner/tied.py").read(); exec(src[:src.index("d = json.loads(open(sys.argv[1]")])
def thdescend(k0, steps, trust=1.0):
    k = np.clip(k0, 1, 10); g = hgains(k); r = t - g.ravel(); J = -p.linear_gains(k)[1].reshape(len(t), n)
    v = np.abs(r).max(); m = len(t); hist = [round(v, 4)]
    for it in range(steps):
        if trust < 1e-3: break
        G = groups(k); ng = G.shape[1]; Jg = J @ G; rep = G.argmax(axis=0)
        c = np.concatenate([np.zeros(ng), [1.0]])
        a = np.block([[Jg, -np.ones((m, 1))], [-Jg, -np.ones((m, 1))]]); b = np.concatenate([-r, r])
        lo_g = np.array([1.0 if k[q] == 1.0 else 1.0 + 1e-6 * (gi + 1) / ng for gi, q in enumerate(rep)])
        hi_g = np.array([10.0 if k[q] == 10.0 else 10.0 - 1e-6 * (gi + 1) / ng for gi, q in enumerate(rep)])
        bounds = [(min(0.0, max(lo_g[gi] - k[q], -trust)), max(0.0, min(hi_g[gi] - k[q], trust))) for gi, q in enumerate(rep)] + [(0, None)]
        lp = linprog(c, A_ub=a, b_ub=b, bounds=bounds, method="highs")
        if lp.status != 0: break
        pred = v - lp.fun
        if pred <= 1e-12: break
        d = G @ lp.x[:ng]; kn = np.clip(k + d, 1, 10); gn = hgains(kn)
        if gn is None: trust /= 4; continue
        rn = t - gn.ravel(); vn = np.abs(rn).max(); ratio = (v - vn) / pred
        if ratio > 0.75 and np.abs(d).max() > 0.99 * trust: trust *= 2
        elif ratio <= 0: trust /= 4
        elif ratio < 0.25: trust /= 2
        if vn < v: k, r, v = kn, rn, vn; J = -p.linear_gains(k)[1].reshape(len(t), n); hist.append(round(v, 4))
    return k, v, it + 1, hist
d = json.loads(open(sys.argv[1]).read())
k = np.array(d["k"]); t0 = time.perf_counter()
k1, v1, its, hist = thdescend(k, int(sys.argv[2]))
print(f"tied harmonic SLP: {hist[0]} -> {v1:.4f} ({len(hist)} accepted) in {its} its {time.perf_counter()-t0:.1f}s; MD {np.abs(t - p.md_gains(k1).ravel()).max():.4f}", flush=True)
json.dump({"k": k1.tolist()}, open("docs/studies/polish_corner/tiedh_out.json", "w"))
