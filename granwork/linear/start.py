"""A start for the linear engine's relaxation that depends on the genome alone.

The relaxed packing q*(k) depends on the stiffness ratios only (every contact energy is linear in
its stiffness, so scaling all k scales the energy and keeps the minimum). About the packing
relaxed with equal stiffnesses, q_ref, its first-order change with theta = log k is one linear
solve per lattice, J = -K^+ d(grad E)/d theta, and

    q0(k) = q_ref + J (theta - mean theta)

starts Newton closer than the lattice does (measured on bench speed's mutation chain, 5 x 6:
4.82 -> 4.16 Hessians per relaxation). Newton still converges to the tolerance of the
relaxation, so the gains move only in the round-off (<= 4e-14 relative against the lattice
start on that chain), and since q0 is a function of the genome and the lattice only, an
evaluation gives the same bits in any process, in any order: serial, ``--workers N`` and a
resumed run agree bit for bit.

The table is built with the series mixing: at equal stiffnesses the published law has a kink
(k_ij jumps from k to k/2 as soon as two neighbours differ), the series law is smooth, and
most neighbours in a material differ. The start need not be exact, only deterministic.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from granwork.linear import dense, packing as linear
from granwork.system.geometry import Lattice

K_REF = 5.5  # the middle of the published stiffness range [1, 10]; q_ref does not depend on it
_LOG_STEP = 1e-4  # central difference of the (linear-in-k_ij, smooth) gradient in log k


@functools.lru_cache(maxsize=8)
def table(lattice: Lattice, contact: str = "harmonic"):
    """(q_ref ``[2n]``, J ``[2n, n]``), read-only; one relaxation and one solve per lattice."""
    n, d, lx, ly = lattice.n, lattice.diameter, lattice.lx, lattice.ly
    k0 = np.full(n, K_REF)
    q_ref = linear.relax(lattice.positions(), k0, d, lx, ly, "series", contact).ravel()
    h = dense.Packing(k0, d, lx, ly, "series", contact).at(q_ref).hessian()
    b = np.empty((2 * n, n))
    for m in range(n):
        up, down = k0.copy(), k0.copy()
        up[m] *= math.exp(_LOG_STEP)
        down[m] *= math.exp(-_LOG_STEP)
        b[:, m] = (dense.Packing(up, d, lx, ly, "series", contact).at(q_ref).gradient
                   - dense.Packing(down, d, lx, ly, "series", contact).at(q_ref).gradient) / (2 * _LOG_STEP)
    # K is singular along the rigid x translation; b has no component along it (internal forces
    # and y-only walls), so the lifted K gives the solution with the centre of mass held
    lifted = h + np.abs(np.diag(h)).max() * linear._translation_projector(n)
    jac = -np.linalg.solve(lifted, b)
    for arr in (q_ref, jac):
        arr.setflags(write=False)
    return q_ref, jac


def predicted(lattice: Lattice, k: np.ndarray, contact: str = "harmonic") -> np.ndarray:
    """The start ``[n, 2]`` for stiffnesses ``k`` ``[n]`` (all > 0) on ``lattice``."""
    q_ref, jac = table(lattice, contact)
    theta = np.log(np.asarray(k, float))
    return (q_ref + jac @ (theta - theta.mean())).reshape(lattice.n, 2)
