"""The four cases' steady states of many small packings at once, each bit for bit as if alone.

On a 5 x 6 lattice a drive is one 54 x 54 complex solve (~45 us of LAPACK) wrapped in a few
dozen small numpy calls, and, between other work, the solve itself runs slower (its code and
data out of cache). Stacked ``[b, ...]`` the materials of a generation share those calls and run
their solves back to back. Each material's numbers are those of ``packing.steady_state_cases``
and ``packing.opening_amplitude_of``: the same element-wise expressions on the same values, one
LAPACK ``gesv`` per matrix (what numpy's stacked solve calls, matrix by matrix), and the opening
amplitude a minimum (exact, whatever the order); so a result does not depend on which materials
shared the batch (tests/test_linear_fast.py checks it).
"""
from __future__ import annotations

import numpy as np

from granwork.linear import packing as linear


def steady_state_cases_many(hessians, mass: float, damping: float, omegas, ports, amplitude: float,
                            phases) -> np.ndarray:
    """``packing.steady_state_cases`` of b dense Hessians ``[b, 2n, 2n]`` with their ports
    ``[b, 3]`` (source, input1, input2) and input-2 phases ``[b]``, one mass and damping: complex
    ``[b, n_omega, 4, n, 2]``."""
    hs = np.asarray(hessians, float)
    b, n2 = hs.shape[:2]
    omegas = np.atleast_1d(np.asarray(omegas, float))
    free = np.empty((b, n2 - 6), int)
    pdofs = np.empty((b, 3), int)
    for k, p in enumerate(ports):
        prt, free[k] = linear._free_dofs(n2, tuple(int(i) for i in p))
        pdofs[k] = 2 * prt
    nf = free.shape[1]
    rows = np.arange(b)[:, None, None]
    hff = hs[rows, free[:, :, None], free[:, None, :]]  # [b, nf, nf]
    hfp = hs[rows, free[:, :, None], pdofs[:, None, :]]  # [b, nf, 3]: only x of a port moves
    up = np.array([linear._case_amplitudes(amplitude, float(ph)) for ph in phases])  # [b, 3, 4]
    rhs = -(hfp @ up)  # matrix by matrix, as packing's [nf, 3] @ [3, 4]
    m, bd = np.full(nf, float(mass)), np.full(nf, float(damping))
    out = np.zeros((b, len(omegas), 2 * (n2 // 2), 4), complex)  # [b, w, DOF, case]
    at = np.arange(b)[:, None]
    for w, omega in enumerate(omegas):
        a = hff.astype(complex)
        a.reshape(b, -1)[:, :: nf + 1] += -omega * omega * m + 1j * omega * bd
        ow = out[:, w]
        ow[at, free] = np.linalg.solve(a, rhs)  # [b, nf, 4]: one gesv per matrix
        ow[at, pdofs] = up
    return np.ascontiguousarray(out.transpose(0, 1, 3, 2)).reshape(b, len(omegas), 4, n2 // 2, 2)


def opening_amplitude_many(u: np.ndarray, amplitude: float, terms: list) -> np.ndarray:
    """``packing.opening_amplitude_of(u[k], amplitude, terms[k])`` for every k: u ``[b, ..., n, 2]``,
    terms b tuples of ``packing.opening_terms``; returns ``[b, ...]``. The contacts are padded to
    the longest list, the padding left out of the minimum (inf)."""
    b = len(terms)
    lead = u.shape[1:-2]
    n2 = 2 * u.shape[-2]
    mp = max(len(t[0]) for t in terms)
    mw = max(len(t[5]) for t in terms)
    i = np.zeros((b, mp), int)
    j = np.zeros((b, mp), int)
    nx = np.zeros((b, mp))
    ny = np.zeros((b, mp))
    w = np.zeros((b, mw), int)
    gap = np.full((b, mp + mw), np.inf)
    valid = np.zeros((b, mp + mw), bool)
    for k, (ik, jk, nxk, nyk, gk, wk) in enumerate(terms):
        c, cw = len(ik), len(wk)
        i[k, :c], j[k, :c], nx[k, :c], ny[k, :c] = ik, jk, nxk, nyk
        w[k, :cw] = wk
        gap[k, :c], gap[k, mp:mp + cw] = gk[:c], gk[c:]
        valid[k, :c], valid[k, mp:mp + cw] = True, True
    uf = (np.asarray(u) / amplitude).reshape(b, -1, n2)  # [b, rest, 2n]

    def dof(idx):
        return np.take_along_axis(uf, idx[:, None, :], axis=2)  # [b, rest, len]

    dx = dof(2 * j) - dof(2 * i)
    dy = dof(2 * j + 1) - dof(2 * i + 1)
    dr = np.abs(dx * nx[:, None, :] + dy * ny[:, None, :])  # overlap change per unit drive
    change = np.concatenate([dr, np.abs(dof(2 * w + 1))], axis=-1)
    with np.errstate(divide="ignore"):
        ratio = np.where(valid[:, None, :], gap[:, None, :] / change, np.inf)
    return np.min(ratio, axis=-1).reshape((b,) + lead)
