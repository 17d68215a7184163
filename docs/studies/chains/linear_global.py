"""Linear-only global search experiments (no MD): strategy, seed, CPU budget -> best linear worst error over time."""
import json, sys, time, math, numpy as np
from granwork.system.material import load_materials
from granwork.measure.objectives import parse_objectives
from granwork.commands.common import model_from_args
from granwork import cli
from granwork.design.polish import _Problem, _split_equal_neighbours
from granwork.design.multistart import descend, hop, make_starts
strategy, seed, budget = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
path = sys.argv[4] if len(sys.argv) > 4 else "tests/data/single_nand_seed1.json"
m = load_materials(path)[0][0]
args = cli.build_parser().parse_args(["polish", path])
model = model_from_args(args, m)
objs = parse_objectives("nand@10,nand@20", "--objectives")
p = _Problem(m, model, objs)
n = len(m.k); lo, hi = p.k_bounds
deltas = np.zeros((1, n)); zero = np.zeros((2, 4))
rng = np.random.default_rng(seed)
t0 = time.process_time()
curve = []; best = [math.inf, None]
def note(v, k):
    if v < best[0]:
        best[0], best[1] = v, k
        curve.append((round(time.process_time() - t0, 1), round(v, 4)))
def f(k):
    g = p.linear_gains(np.clip(k, 1, 10), False)[0]
    return float(np.abs(p.targets - g).max())
def left(): return time.process_time() - t0 < budget
nd = 0
if strategy == "mbh":
    for kind, k0 in make_starts(_split_equal_neighbours(p, m.k.copy()), 4, rng):
        k, v = descend(p, k0, deltas, zero, lo, hi, 300); nd += 1; note(v, k)
    while left():
        k, v = descend(p, hop(best[1], 1.0, rng), deltas, zero, lo, hi, 300); nd += 1; note(v, k)
elif strategy.startswith("pool"):
    P = int(strategy[4:] or 8)
    chains = []
    for i in range(P):
        k, v = descend(p, rng.uniform(1, 10, n), deltas, zero, lo, hi, 300); nd += 1; note(v, k); chains.append([k, v])
    i = 0
    while left():
        c = chains[i % P]; i += 1
        k, v = descend(p, hop(c[0], 1.0, rng), deltas, zero, lo, hi, 300); nd += 1; note(v, k)
        if v < c[1]: c[0], c[1] = k, v
elif strategy.startswith("pbh"):
    # pool basin hopping: P distinct minima; a hop from a member drawn by rank (weights 1/(r+1)); the
    # result replaces the nearest member if within DIST and better, else the worst if better than it
    P = int(strategy[3:] or 8); DIST = 1.0
    pool = []
    for kind, k0 in make_starts(_split_equal_neighbours(p, m.k.copy()), 4, rng):
        k, v = descend(p, k0, deltas, zero, lo, hi, 300); nd += 1; note(v, k); pool.append([k, v])
    while left():
        pool.sort(key=lambda c: c[1])
        wts = 1.0 / (np.arange(len(pool)) + 1); wts /= wts.sum()
        c = pool[rng.choice(len(pool), p=wts)]
        k, v = descend(p, hop(c[0], 1.0, rng), deltas, zero, lo, hi, 300); nd += 1; note(v, k)
        dist = [np.abs(k - q[0]).max() for q in pool]
        j = int(np.argmin(dist))
        if dist[j] < DIST:
            if v < pool[j][1]: pool[j] = [k, v]
        elif len(pool) < P: pool.append([k, v])
        elif v < pool[-1][1]: pool[-1] = [k, v]
elif strategy.startswith("cma"):
    # plain CMA-ES (Hansen's tutorial), box by clipping + quadratic penalty, restarts with doubled population (IPOP)
    lam0 = int(strategy[3:] or 0) or 4 + int(3 * math.log(n))
    lam = lam0
    while left():
        mean = rng.uniform(1, 10, n); sigma = 3.0
        mu = lam // 2; w = np.log(mu + 0.5) - np.log(np.arange(1, mu + 1)); w /= w.sum(); mueff = 1 / (w ** 2).sum()
        cc = (4 + mueff / n) / (n + 4 + 2 * mueff / n); cs = (mueff + 2) / (n + mueff + 5)
        c1 = 2 / ((n + 1.3) ** 2 + mueff); cmu = min(1 - c1, 2 * (mueff - 2 + 1 / mueff) / ((n + 2) ** 2 + mueff))
        damps = 1 + 2 * max(0, math.sqrt((mueff - 1) / (n + 1)) - 1) + cs; chin = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))
        pc = np.zeros(n); ps = np.zeros(n); B = np.eye(n); D = np.ones(n); C = np.eye(n); g = 0; hist = []
        while left():
            z = rng.standard_normal((lam, n)); y = z * D @ B.T; x = mean + sigma * y
            xc = np.clip(x, 1, 10)
            fit = np.array([f(xi) + 0.01 * ((x[j] - xc[j]) ** 2).sum() for j, xi in enumerate(xc)])
            order = np.argsort(fit); jb = order[0]; note(fit[jb], xc[jb])
            yw = w @ y[order[:mu]]; mean = mean + sigma * yw
            ps = (1 - cs) * ps + math.sqrt(cs * (2 - cs) * mueff) * (B @ ((B.T @ yw) / D))
            hsig = np.linalg.norm(ps) / math.sqrt(1 - (1 - cs) ** (2 * (g + 1))) / chin < 1.4 + 2 / (n + 1)
            pc = (1 - cc) * pc + hsig * math.sqrt(cc * (2 - cc) * mueff) * yw
            yk = y[order[:mu]]
            C = (1 - c1 - cmu) * C + c1 * (np.outer(pc, pc) + (not hsig) * cc * (2 - cc) * C) + cmu * (yk.T * w) @ yk
            sigma *= math.exp((cs / damps) * (np.linalg.norm(ps) / chin - 1))
            C = np.triu(C) + np.triu(C, 1).T; D2, B = np.linalg.eigh(C); D = np.sqrt(np.maximum(D2, 1e-20))
            g += 1; hist.append(fit[jb])
            if sigma * D.max() < 1e-3 or (len(hist) > 60 and min(hist[-60:]) >= min(hist[:-60]) - 1e-4):
                break
        k, v = descend(p, best[1], deltas, zero, lo, hi, 300); nd += 1; note(v, k)
        lam = lam * 2 if "ipop" in sys.argv else lam
print(json.dumps({"strategy": strategy, "seed": seed, "best": round(best[0], 4), "descents": nd, "evals": p.linear_runs,
                  "cpu": round(time.process_time() - t0, 1), "curve": curve[-8:]}))
