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

# materials per stacked solve: a generation of 50 at once ran slower than two of 25 inside an
# evolution's loop (bench speed's chain, 2 cores: 104-131 against 123-143 us per material)
CHUNK = 25


def steady_state_cases_many(hessians, mass: float, damping: float, omegas, ports, amplitude: float,
                            phases) -> np.ndarray:
    """``packing.steady_state_cases`` of b dense Hessians ``[b, 2n, 2n]`` with their ports
    ``[b, 3]`` (source, input1, input2) and input-2 phases ``[b]``, one mass and damping: complex
    ``[b, n_omega, 4, n, 2]``."""
    return np.concatenate([_cases(hessians[s:s + CHUNK], mass, damping, omegas, ports[s:s + CHUNK], amplitude,
                                  phases[s:s + CHUNK]) for s in range(0, len(hessians), CHUNK)])


def _cases(hessians, mass, damping, omegas, ports, amplitude, phases) -> np.ndarray:
    """``steady_state_cases_many`` of one chunk."""
    b, n2 = len(hessians), hessians[0].shape[0]
    omegas = np.atleast_1d(np.asarray(omegas, float))
    nf = n2 - 6
    free = np.empty((b, nf), int)
    pdofs = np.empty((b, 3), int)
    hff = np.empty((b, nf, nf), complex)  # packing's hff.astype(complex): (h, +0.0)
    hfp = np.empty((b, nf, 3))
    for k, (h, p) in enumerate(zip(hessians, ports)):
        prt, free[k] = linear._free_dofs(n2, p if type(p) is tuple else tuple(map(int, p)))
        pdofs[k] = 2 * prt
        hf = np.asarray(h, float).take(free[k], axis=0)  # packing's blocks, taken the same way
        hff[k] = hf.take(free[k], axis=1)
        hfp[k] = hf.take(pdofs[k], axis=1)  # only x of a port moves
    up = np.array([linear._case_amplitudes(amplitude, float(ph)) for ph in phases])  # [b, 3, 4]
    rhs = -(hfp @ up)  # matrix by matrix, as packing's [nf, 3] @ [3, 4]
    m, bd = np.full(nf, float(mass)), np.full(nf, float(damping))
    out = np.zeros((b, len(omegas), n2, 4), complex)  # [b, w, DOF, case]
    at = np.arange(b)[:, None]
    for w, omega in enumerate(omegas):
        a = hff if w == len(omegas) - 1 else hff.copy()  # the last frequency takes the blocks themselves
        a.reshape(b, -1)[:, :: nf + 1] += -omega * omega * m + 1j * omega * bd
        ow = out[:, w]
        ow[at, free] = np.linalg.solve(a, rhs)  # [b, nf, 4]: one gesv per matrix
        ow[at, pdofs] = up
    return np.ascontiguousarray(out.transpose(0, 1, 3, 2)).reshape(b, len(omegas), 4, n2 // 2, 2)


def opening_amplitude_many(u: np.ndarray, amplitude: float, diameter: float, points):
    """``packing.opening_amplitude_of(u[k], amplitude, points[k].opening_terms(diameter))`` for
    every k: u ``[b, ..., n, 2]``, points b ``granwork.linear.dense.Point`` of the packings;
    returns (``[b, ...]``, ok ``[b]``: the packing has a contact, without which packing's minimum
    has nothing to take and raises). Every pair a point evaluated and every disk is taken, those
    not in contact (and the padding to the longest pair list) left out of the minimum as inf: the
    contacts' ratios are the same numbers, and a minimum does not depend on what else is there."""
    b = len(points)
    lead = u.shape[1:-2]
    n = u.shape[-2]
    mp = max(len(p.r) for p in points)
    i = np.zeros((b, mp), int)
    j = np.zeros((b, mp), int)
    dxy = np.zeros((b, 2, mp))
    r = np.ones((b, mp))
    on = np.zeros((b, mp), bool)
    for k, p in enumerate(points):
        c = len(p.r)
        i[k, :c], j[k, :c] = p.pairs[:2]
        dxy[k, :, :c], r[k, :c], on[k, :c] = p.dx, p.r, p.on
    dw = np.array([p.dw for p in points])  # [b, n]: distance to the nearer wall
    wall = np.array([p.bot | p.top for p in points])
    uf = (np.asarray(u) / amplitude).reshape(b, -1, 2 * n)  # [b, rest, 2n]

    def dof(idx):
        return np.take_along_axis(uf, idx[:, None, :], axis=2)  # [b, rest, mp]

    dx = dof(2 * j) - dof(2 * i)
    dy = dof(2 * j + 1) - dof(2 * i + 1)
    dr = np.abs(dx * (dxy[:, 0] / r)[:, None, :] + dy * (dxy[:, 1] / r)[:, None, :])  # overlap change per unit drive
    # 0/0 only where a pair out of contact sits at r = D exactly: masked, so not worth a warning
    with np.errstate(divide="ignore", invalid="ignore"):
        pairs = np.where(on[:, None, :], (diameter - r)[:, None, :] / dr, np.inf)
        walls = np.where(wall[:, None, :], (diameter / 2 - dw)[:, None, :] / np.abs(uf[..., 1::2]), np.inf)
    return np.minimum(pairs.min(axis=-1), walls.min(axis=-1)).reshape((b,) + lead), on.any(axis=1) | wall.any(axis=1)
