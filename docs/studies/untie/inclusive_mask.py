"""Variant run: the polish CLI with sample_errors' clip mask inclusive (a disk exactly at its bound
keeps its one-sided inward derivative; main's strict mask zeroes it). Usage: python inclusive_mask.py ARGV..."""
import sys

import numpy as np

from granwork import cli
from granwork.design import multistart as MS
from granwork.system.material import K_MAX, K_MIN


def sample_errors(p, k, deltas, offset, jacobian=True):
    n = len(k)
    k_lo, k_hi = getattr(p, "k_bounds", (K_MIN, K_MAX))
    t = p.targets.ravel()
    res = np.empty((len(deltas), t.size))
    jac = np.empty((len(deltas), t.size, n)) if jacobian else None
    for s, d in enumerate(deltas):
        ks = np.clip(k + d, k_lo, k_hi)
        g, dg = p.linear_gains(ks, jacobian)
        res[s] = t - g.ravel() - offset.ravel()
        if jacobian:
            inside = (k + d >= k_lo) & (k + d <= k_hi)
            jac[s] = -dg.reshape(t.size, n) * inside
    return res, jac


MS.sample_errors = sample_errors
sys.exit(cli.main(sys.argv[1:]))
