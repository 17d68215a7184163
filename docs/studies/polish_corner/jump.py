import json, sys, numpy as np
src = open("docs/studies/polish_corner/tied.py").read(); exec(src[:src.index("d = json.loads(open(sys.argv[1]")])
d = json.loads(open(sys.argv[1]).read())
k = np.array(d["k"]); g0 = p.linear_gains(k, False)[0]
G = groups(k)
for i in range(n):
    for s in (1e-5, -1e-5):
        kk = k.copy(); kk[i] = np.clip(kk[i] + s, 1, 10)
        if kk[i] == k[i]: continue
        dg = np.abs(p.linear_gains(kk, False)[0] - g0).max()
        if dg > 1e-3: print(i, s, "k", k[i], "jump", round(dg, 4), "group size", int(G[i] @ G.sum(0)))
for gi in range(G.shape[1]):
    mem = np.flatnonzero(G[:, gi])
    if len(mem) < 2: continue
    for s in (-1e-5, -1e-3):
        kk = k.copy(); kk[mem] = np.clip(kk[mem] + s, 1, 10)
        print("group", mem.tolist(), s, "jump", round(np.abs(p.linear_gains(kk, False)[0] - g0).max(), 5))
kk = k.copy(); kk[k == 10] -= 1e-3
print("all 10s down 1e-3: jump", round(np.abs(p.linear_gains(kk, False)[0] - g0).max(), 5))
off = hgains(k) - g0
gl = p.linear_gains(k); r = t - gl[0].ravel() - off.ravel(); J = -gl[1].reshape(len(t), n)
ng = G.shape[1]; Jg = J @ G; rep = G.argmax(axis=0); m = len(t); trust = 1e-3
c = np.concatenate([np.zeros(ng), [1.0]])
a = np.block([[Jg, -np.ones((m, 1))], [-Jg, -np.ones((m, 1))]]); b = np.concatenate([-r, r])
bounds = [(max(1 - k[q], -trust), min(10 - k[q], trust)) for q in rep] + [(0, None)]
lp = linprog(c, A_ub=a, b_ub=b, bounds=bounds, method="highs")
d = G @ lp.x[:ng]
print("d nonzero", [(i, round(d[i], 5), k[i]) for i in np.flatnonzero(np.abs(d) > 1e-9)])
kn = np.clip(k + d, 1, 10)
print("jump", np.abs(p.linear_gains(kn, False)[0] - g0).max())
for i in np.flatnonzero(np.abs(d) > 1e-9):
    kk = k.copy(); kk[i] = kn[i]; print(i, "alone jump", round(np.abs(p.linear_gains(kk, False)[0] - g0).max(), 5))
