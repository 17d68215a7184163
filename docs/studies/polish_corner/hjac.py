import json, sys, time, numpy as np
exec(open("docs/studies/polish_corner/hdesc.py").read().split("d = json.loads")[0])
def hjac(k, g0, h=1e-3):
    J = np.empty((len(t), n))
    for i in range(n):
        kk = k.copy(); s = h if k[i] + h <= 10 else -h; kk[i] += s
        J[:, i] = (hgains(kk).ravel() - g0.ravel()) / s
    return -J
def hdescend2(k0, steps, trust=1.0):
    k = k0.copy(); g = hgains(k); r = t - g.ravel(); J = hjac(k, g); v = np.abs(r).max()
    c = np.concatenate([np.zeros(n), [1.0]]); m = len(t); hist = [round(v, 4)]
    Jl = -p.linear_gains(k)[1].reshape(len(t), n)
    print("|J_h - J_lin| max", np.abs(J - Jl).max().round(3), "rel", (np.linalg.norm(J - Jl) / np.linalg.norm(Jl)).round(3), flush=True)
    for it in range(steps):
        if trust < 1e-3: break
        a = np.block([[J, -np.ones((m, 1))], [-J, -np.ones((m, 1))]]); b = np.concatenate([-r, r])
        bounds = [(max(1 - k[i], -trust), min(10 - k[i], trust)) for i in range(n)] + [(0, None)]
        lp = linprog(c, A_ub=a, b_ub=b, bounds=bounds, method="highs")
        if lp.status != 0: break
        pred = v - lp.fun
        if pred <= 1e-12: break
        d = lp.x[:n]; kn = np.clip(k + d, 1, 10); gn = hgains(kn)
        if gn is None: trust /= 4; continue
        rn = t - gn.ravel(); vn = np.abs(rn).max(); ratio = (v - vn) / pred
        if ratio > 0.75 and np.abs(d).max() > 0.99 * trust: trust *= 2
        elif ratio <= 0: trust /= 4
        elif ratio < 0.25: trust /= 2
        if vn < v:
            k, r, v, g = kn, rn, vn, gn; J = hjac(k, g); hist.append(round(v, 4))
    return k, v, it + 1, hist
d = json.loads(open(sys.argv[1]).read())
k = np.array(d["k"]); t0 = time.perf_counter()
k1, v1, its, hist = hdescend2(k, int(sys.argv[2]))
print(f"harmonic-Jacobian SLP from corner: {hist} in {its} its {time.perf_counter()-t0:.1f}s; MD there: {np.abs(t - p.md_gains(k1).ravel()).max():.4f}")
json.dump({"k": k1.tolist()}, open("docs/studies/polish_corner/hjac_out.json", "w"))
