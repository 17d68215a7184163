import time
exec(open("docs/studies/polish_corner/ls_try.py").read().split("for s in range")[0])
for s in range(6):
    k0 = rng.uniform(1, 10, n)
    tr = []
    t0 = time.perf_counter()
    k, v = MS.descend(p, k0, z, off, *box, 300, tr)
    vals = [v]
    for rep in range(8):
        k, v = MS.descend(p, k, z, off, *box, 300, tr)
        vals.append(v)
    print(s, len(tr), f"{time.perf_counter()-t0:.2f}s", " ".join(f"{x:.3f}" for x in vals), flush=True)
