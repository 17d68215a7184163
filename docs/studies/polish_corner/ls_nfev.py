import time, numpy as np
exec(open("docs/studies/polish_corner/ls_try.py").read().split("for s in range")[0])
for s in range(6):
    k0 = rng.uniform(1, 10, n)
    out = []
    for nf in (20, 50, 100, 200, 400):
        t0 = time.perf_counter()
        ls = least_squares(fun, k0, jac=jac, bounds=(1, 10), method="trf", max_nfev=nf)
        t1 = time.perf_counter()
        k3, v3 = MS.descend(p, ls.x, z, off, *box, 300)
        out.append(f"{nf}:{np.abs(fun(ls.x)).max():.3f}->{v3:.3f}({t1-t0:.2f}+{time.perf_counter()-t1:.2f}s)")
    print(s, " ".join(out), flush=True)
