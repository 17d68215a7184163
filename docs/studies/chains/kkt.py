"""Is the corner (docs/studies/polish_corner/corner13.json, the default's S = 13 result) a stationary point of
the linearised minimax with the MD offset? LP of descend() at several trust radii, with the search's strict
clip mask (a disk at a bound has a zero Jacobian column) and with the inclusive one (it may move inward);
predicted and actual linear + offset worst error at the LP's step."""
import json, numpy as np
from scipy.optimize import linprog
from granwork.system.material import load_materials
from granwork.measure.objectives import parse_objectives
from granwork.commands.common import model_from_args
from granwork import cli
from granwork.design.polish import _Problem
if __name__ == "__main__":
    m = load_materials("tests/data/single_nand_seed1.json")[0][0]
    model = model_from_args(cli.build_parser().parse_args(["polish", "tests/data/single_nand_seed1.json"]), m)
    p = _Problem(m, model, parse_objectives("nand@10,nand@20", "--objectives"))
    k = np.array(json.load(open("docs/studies/polish_corner/corner13.json"))["k"])
    n = len(k)
    g, dg = p.linear_gains(k)
    md = p.md_gains(k)
    off = md - g
    t = p.targets.ravel()
    r = t - g.ravel() - off.ravel()
    v = np.abs(r).max()
    print("V (linear + offset) =", round(v, 5), "linear alone", round(float(np.abs(t - g.ravel()).max()), 5),
          "active (|r| > V - 1e-4):", int((np.abs(r) > v - 1e-4).sum()), "of", r.size,
          "at 10:", int((k >= 10 - 1e-9).sum()), "at 1:", int((k <= 1 + 1e-9).sum()))
    J = -dg.reshape(t.size, n)
    for mask in ("strict", "inclusive"):
        inside = (k > 1) & (k < 10) if mask == "strict" else np.ones(n, bool)
        Jm = J * inside
        for trust in (1e-4, 1e-3, 1e-2, 0.1, 1.0):
            c = np.r_[np.zeros(n), 1.0]
            A = np.block([[Jm, -np.ones((t.size, 1))], [-Jm, -np.ones((t.size, 1))]])
            b = np.r_[-r, r]
            bounds = [(max(1 - k[i], -trust), min(10 - k[i], trust)) for i in range(n)] + [(0, None)]
            lp = linprog(c, A_ub=A, b_ub=b, bounds=bounds, method="highs")
            d = lp.x[:n]
            g2 = p.linear_gains(np.clip(k + d, 1, 10), False)[0]
            actual = float(np.abs(t - g2.ravel() - off.ravel()).max())
            moved = np.flatnonzero(np.abs(d) > 1e-12)
            print(f"{mask:9s} trust {trust:g}: LP predicts {lp.fun:.5f} (decrease {v - lp.fun:.2e}), actual {actual:.5f}; "
                  f"moves {len(moved)} disks, of them at a bound {int(((k[moved] >= 10 - 1e-9) | (k[moved] <= 1 + 1e-9)).sum())}")
    # what jumps at the strict LP's step of trust 0.01: ties among the moved disks, or the contact network?
    from granwork.linear import packing as linear
    lat = p.material.lattice
    inside = (k > 1) & (k < 10)
    for trust in (1e-3, 1e-2):
        bounds = [(max(1 - k[i], -trust), min(10 - k[i], trust)) for i in range(n)] + [(0, None)]
        Jm = J * inside
        A = np.block([[Jm, -np.ones((t.size, 1))], [-Jm, -np.ones((t.size, 1))]])
        lp = linprog(np.r_[np.zeros(n), 1.0], A_ub=A, b_ub=np.r_[-r, r], bounds=bounds, method="highs")
        k2 = np.clip(k + lp.x[:n], 1, 10)
        for lab, kk in (("corner", k), (f"step {trust:g}", k2)):
            pos = p.linear.relax(p.at(kk), p.model).relaxed
            i, j, *_ = linear.contacts(pos, lat.diameter, lat.lx, lat.ly)
            ties = int(np.sum(kk[i] == kk[j]))
            print(f"{lab}: {len(i)} contacts, {ties} between equal disks")
