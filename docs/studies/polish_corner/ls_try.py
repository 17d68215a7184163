import time, sys, numpy as np
from scipy.optimize import least_squares
from granwork.system.material import load_materials
from granwork.measure.objectives import parse_objectives
from granwork.commands.common import model_from_args
from granwork import cli
from granwork.design.polish import _Problem
from granwork.design import multistart as MS
m = load_materials("tests/data/single_nand_seed1.json")[0][0]
args = cli.build_parser().parse_args(["polish", "x"])
model = model_from_args(args, m)
p = _Problem(m, model, parse_objectives("nand@10,nand@20", "o"))
n = m.n; t = p.targets.ravel(); off = np.zeros_like(p.targets); z = np.zeros((1, n))
box = np.full(n, 1.0), np.full(n, 10.0)
rng = np.random.default_rng(int(sys.argv[1]) if len(sys.argv) > 1 and sys.argv[1].isdigit() else 10)
def fun(k): return t - p.linear_gains(k)[0].ravel()
def jac(k): return -p.linear_gains(k)[1].reshape(len(t), n)
for s in range(8):
    k0 = rng.uniform(1, 10, n)
    t0 = time.perf_counter(); r0 = p.linear_runs
    k1, v1 = MS.descend(p, k0, z, off, *box, 300)
    t1 = time.perf_counter(); r1 = p.linear_runs
    ls = least_squares(fun, k0, jac=jac, bounds=(1, 10), method="trf", max_nfev=200)
    v_ls = np.abs(fun(ls.x)).max()
    t2 = time.perf_counter(); r2 = p.linear_runs
    k3, v3 = MS.descend(p, ls.x, z, off, *box, 300)
    t3 = time.perf_counter()
    print(f"start {s}: SLP {v1:.4f} ({t1-t0:.2f}s {r1-r0} ev) | LS {v_ls:.4f} rss {np.sum(fun(ls.x)**2):.2e} ({t2-t1:.2f}s nfev {ls.nfev}) -> SLP {v3:.4f} ({t3-t2:.2f}s)", flush=True)
