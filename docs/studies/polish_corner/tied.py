import json, sys, time, numpy as np
exec(open("docs/studies/polish_corner/hdesc.py").read().split("d = json.loads")[0])
from granwork.linear import packing as linpack
lat = p.material.lattice
def groups(k):
    pos = p.linear.relax(p.at(k), p.model).relaxed
    i, j, *_ = linpack.contacts(pos, lat.diameter, lat.lx, lat.ly)
    parent = list(range(n))
    def find(a):
        while parent[a] != a: parent[a] = parent[parent[a]]; a = parent[a]
        return a
    for a, b in zip(i, j):
        if k[a] == k[b]: parent[find(a)] = find(b)
    roots = sorted(set(find(a) for a in range(n)))
    G = np.zeros((n, len(roots)))
    for a in range(n): G[a, roots.index(find(a))] = 1
    return G
def tdescend(k0, off, steps, trust=1.0):
    k = np.clip(k0, 1, 10); g = p.linear_gains(k); r = t - g[0].ravel() - off.ravel(); J = -g[1].reshape(len(t), n)
    v = np.abs(r).max(); m = len(t)
    for it in range(steps):
        if trust < 1e-3: break
        G = groups(k); ng = G.shape[1]; Jg = J @ G
        rep = G.argmax(axis=0)  # a member of each group
        c = np.concatenate([np.zeros(ng), [1.0]])
        a = np.block([[Jg, -np.ones((m, 1))], [-Jg, -np.ones((m, 1))]]); b = np.concatenate([-r, r])
        # a group off a bound stops short of it by its own margin: two groups never become equal by a clip
        lo_g = np.array([1.0 if k[q] == 1.0 else 1.0 + 1e-6 * (gi + 1) / ng for gi, q in enumerate(rep)])
        hi_g = np.array([10.0 if k[q] == 10.0 else 10.0 - 1e-6 * (gi + 1) / ng for gi, q in enumerate(rep)])
        bounds = [(min(0.0, max(lo_g[gi] - k[q], -trust)), max(0.0, min(hi_g[gi] - k[q], trust))) for gi, q in enumerate(rep)] + [(0, None)]
        lp = linprog(c, A_ub=a, b_ub=b, bounds=bounds, method="highs")
        if lp.status != 0: break
        pred = v - lp.fun
        if pred <= 1e-12: break
        d = G @ lp.x[:ng]; kn = np.clip(k + d, 1, 10)
        gn = p.linear_gains(kn); rn = t - gn[0].ravel() - off.ravel(); vn = np.abs(rn).max(); ratio = (v - vn) / pred
        if ratio > 0.75 and np.abs(d).max() > 0.99 * trust: trust *= 2
        elif ratio <= 0: trust /= 4
        elif ratio < 0.25: trust /= 2
        if len(sys.argv) > 2: print(it, "trust", trust, "pred", round(pred, 5), "v", round(v, 5), "vn", round(vn, 5), "ratio", round(ratio, 3), "|d|", round(np.abs(d).max(), 4), "lin pred at d", round(float(np.abs(r + J @ d).max()), 5))
        if vn < v: k, r, v, J = kn, rn, vn, -gn[1].reshape(len(t), n)
    return k, v, it + 1
d = json.loads(open(sys.argv[1]).read())
k = np.array(d["k"]); off = hgains(k) - p.linear_gains(k, False)[0]
G = groups(k); print("groups", G.shape[1], "of", n, "sizes", sorted(G.sum(0).astype(int))[-5:])
t0 = time.perf_counter()
k1, v1, its = tdescend(k, off, 300)
hg = hgains(k1)
print(f"tied SLP from corner (lin+off) {v1:.4f} in {its} its {time.perf_counter()-t0:.1f}s; harmonic {np.abs(t - hg.ravel()).max():.4f}")
kp, vp = MS.descend(p, k, z, off, *box, 300)
print(f"plain SLP from corner {vp:.4f}")
json.dump({"k": k1.tolist()}, open("docs/studies/polish_corner/tied_out.json", "w"))
