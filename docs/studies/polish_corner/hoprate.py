import json, sys, time, numpy as np
exec(open("docs/studies/polish_corner/hdesc.py").read().split("d = json.loads")[0])
d = json.loads(open(sys.argv[1]).read())
k = np.array(d["k"]); off = hgains(k) - p.linear_gains(k, False)[0]
v0 = np.abs(t - hgains(k).ravel()).max()
N = int(sys.argv[2])
def sparse(k, m):
    kk = k.copy(); idx = rng.choice(n, m, replace=False); kk[idx] = rng.uniform(1, 10, m); return kk
kinds = {"s0.5": lambda: np.clip(k + rng.normal(0, 0.5, n), 1, 10), "default": lambda: MS.hop(k, 1.0, rng),
         "s2": lambda: np.clip(k + rng.normal(0, 2, n), 1, 10), "sparse3": lambda: sparse(k, 3), "sparse8": lambda: sparse(k, 8)}
for name, f in kinds.items():
    vals = []; t0 = time.perf_counter(); hits = 0
    for i in range(N):
        kl, vl = MS.descend(p, f(), z, off, *box, 300)
        if vl < v0:
            hg = hgains(kl); vh = np.abs(t - hg.ravel()).max() if hg is not None else 9; vals.append((round(vl, 3), round(vh, 3)))
    print(name, f"{time.perf_counter()-t0:.1f}s", "below corner (lin+off, harm):", vals, flush=True)
