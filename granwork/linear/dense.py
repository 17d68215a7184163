"""Energy, forces and Hessian of a small packing in a few dozen numpy calls per point.

``granwork.linear.packing`` finds the contacts at every point (pair list, mask, compress, index)
and assembles the Hessian from index arrays built per call; on a 5 x 6 lattice (435 candidate
pairs, 60 DOFs) that is call overhead, not arithmetic. Here the index arrays of the all-pairs
list are built once per lattice size, every candidate pair is evaluated and the ones not in
contact are zeroed. The results are *bit-identical* to ``packing.contact_terms`` /
``energy_and_forces`` / ``hessian``: the per-contact arithmetic is the same expressions, the
sums run over the pairs in the same order (``np.bincount`` adds sequentially, and adding the
zeros of the non-touching pairs changes no bit), and the energy sums the compressed contacts
as packing does. That keeps the relaxation, and every gain downstream, exactly what it was.

Meant for n <= ``packing._ALL_PAIRS_MAX_N`` (the all-pairs list, of which only the pairs within
reach are evaluated: ``DRIFT``); DOF order ``x0, y0, x1, ...``.
"""
from __future__ import annotations

import functools

import numpy as np

from granwork.linear import law as linear


@functools.lru_cache(maxsize=16)
def layout(n: int):
    """Index arrays of the all-pairs list of ``n`` disks (the pair order of ``packing.contacts``).

    Returns ``(i, j, gi, gj, flat)``: the pairs ``[P]`` (i < j); the DOFs ``[2, P]`` (x row, then
    y) of i and of j, which are also the bins of the pairs' force terms; the flat Hessian entries ``[16 P + n]``, row-major in
    ``[2n, 2n]``: the blocks ii, jj, ij, ji of ``packing._hessian_coo``, each as entries xx, xy,
    yx, yy over the pairs, then a wall yy per disk.
    """
    i, j = np.triu_indices(n, 1)
    # entry-major within each group ([group, entry, pair]): a bin of the Hessian still receives
    # its terms in packing's order (one entry type per bin and group, the pairs in order)
    a, b = linear._BLOCK_A[:, None], linear._BLOCK_B[:, None]
    ii, jj = 2 * i[None, :], 2 * j[None, :]
    rows = np.concatenate([ii + a, jj + a, ii + a, jj + a], axis=None)
    cols = np.concatenate([ii + b, jj + b, jj + b, ii + b], axis=None)
    wall = 2 * np.arange(n) + 1
    flat = np.concatenate([rows * 2 * n + cols, wall * 2 * n + wall])
    for arr in (i, j, flat):
        arr.setflags(write=False)
    gi = np.stack([2 * i, 2 * i + 1])
    gj = np.stack([2 * j, 2 * j + 1])
    gi.setflags(write=False)
    gj.setflags(write=False)
    return i, j, gi, gj, flat


# Pairs evaluated: those within CANDIDATE_REACH of each other at a reference configuration. While
# no disk has moved by DRIFT (in x or y) from it, no other pair can touch (its distance shrinks by
# at most 2 sqrt(2) DRIFT); past that the reference moves. The reach leaves out next-nearest
# lattice neighbours (~1.65 D apart), a fifth of the 435 pairs of 5 x 6 remain. Which superset of
# the contacts is evaluated changes no bit: the others only add zeros.
DRIFT = 0.1  # diameters


def candidate_reach(drift: float) -> float:
    """Diameters within which a pair can touch while no disk moves by ``drift`` diameters (in x or
    y) from the reference: its distance shrinks by at most 2 sqrt(2) drift."""
    return 1.0 + 2.0 * np.sqrt(2.0) * drift + 1e-9


CANDIDATE_REACH = candidate_reach(DRIFT)  # diameters


def within_reach(q: np.ndarray, gi: np.ndarray, gj: np.ndarray, lx: float, diameter: float,
                 drift: float = DRIFT) -> np.ndarray:
    """Mask ``[..., P]`` of the pairs (DOF index arrays ``gi``, ``gj`` ``[2, P]``) that can touch
    while no disk has moved by ``drift`` diameters (in x or y) from q ``[..., 2n]``: closer than
    ``candidate_reach(drift)`` diameters (minimum image in x)."""
    reach = candidate_reach(drift)
    dxy = q[..., gj] - q[..., gi]
    dx = dxy[..., 0, :]
    dx -= np.rint(dx / lx) * lx
    dy = dxy[..., 1, :]
    return dx * dx + dy * dy < (reach * diameter) ** 2


def select(sel: np.ndarray, i, j, gi, gj, flat):
    """The layout arrays of ``layout`` restricted to the pairs ``sel`` (ascending)."""
    p = len(i)
    blocks = flat[:16 * p].reshape(4, 4, p)[:, :, sel].ravel()
    return i[sel], j[sel], gi[:, sel], gj[:, sel], np.concatenate([blocks, flat[16 * p:]])


class Point:
    """The contact terms of one configuration (every candidate pair, zero where not touching)."""
    __slots__ = ("packing", "q", "pairs", "on", "dx", "r", "de", "d2e", "bot", "top", "dw", "d2w", "energy",
                 "gradient", "_hessian")

    def hessian(self) -> np.ndarray:
        """The Hessian ``[2n, 2n]`` here (computed once; do not modify it)."""
        return self._hessian if self._hessian is not None else self.packing.hessian(self)

    def contacts(self):
        """``packing.contacts`` and ``packing._wall_contacts`` here: ``(i, j, dx, dy, r)`` and
        ``(w, d, sign)``, in their orders."""
        on = self.on
        bot, top = np.flatnonzero(self.bot), np.flatnonzero(self.top)
        w = np.concatenate([bot, top])
        sign = np.concatenate([np.ones(len(bot)), -np.ones(len(top))])
        i, j = self.pairs[:2]
        return (i[on], j[on], self.dx[0, on], self.dx[1, on], self.r[on]), (w, self.dw[w], sign)

    def opening_terms(self, diameter: float) -> tuple:
        """``packing.opening_terms(diameter, *self.contacts())``, the same arrays without the wall
        signs (half the calls: the drive of a small packing pays it once per material)."""
        on = self.on
        i, j = self.pairs[:2]
        r = self.r[on]
        w = np.concatenate([np.flatnonzero(self.bot), np.flatnonzero(self.top)])
        return (i[on], j[on], self.dx[0, on] / r, self.dx[1, on] / r,
                np.concatenate([diameter - r, diameter / 2 - self.dw[w]]), w)


class Packing:
    """One material's energy landscape: ``at(q)`` evaluates a configuration q ``[2n]``."""

    def __init__(self, k, diameter, lx, ly, mixing="published", contact="harmonic"):
        linear._check(mixing, contact)
        self.k = np.asarray(k, float)
        self.n = n = len(self.k)
        self.diameter, self.lx, self.ly = float(diameter), float(lx), float(ly)
        if not ly >= diameter:  # a disk could then touch both walls; packing handles that case
            raise ValueError(f"dense.Packing needs ly >= diameter, got {ly} < {diameter}")
        self.contact = contact
        self._layout = layout(n)
        i, j = self._layout[:2]
        kij = linear.pair_stiffness(self.k[i], self.k[j], mixing)
        # per pair: k_ij and packing._radial's factors, taken out of the loop where the order of
        # operations allows it (0.5 * k * s * s is (0.5 * k) * s * s, -k * s is (-k) * s)
        self._per_pair = (kij, 0.5 * kij, -kij, kij / (diameter * diameter))
        self.radius = diameter / 2
        self.half_kw, self.neg_kw = 0.5 * self.k, -self.k
        self.c2w = self.k / (self.radius * self.radius)
        self._ref = None

    def _reach(self, q: np.ndarray) -> None:
        """Evaluate the pairs within reach of q from now on (q the new reference)."""
        i, j, gi, gj, flat = self._layout
        sel = np.flatnonzero(within_reach(q, gi, gj, self.lx, self.diameter))
        self.pairs = select(sel, *self._layout)
        self.kij, self.half_k, self.neg_k, self.c2 = (v[sel] for v in self._per_pair)
        self._ref = q.copy()

    def at(self, q: np.ndarray) -> Point:
        """Energy, gradient dE/dq ``[2n]`` (and, on demand, the Hessian) at q ``[2n]`` (kept: do
        not modify q afterwards)."""
        p = Point()
        p.packing = self
        p.q = q
        p._hessian = None
        n, lx, ly, cut = self.n, self.lx, self.ly, self.diameter
        if self._ref is None or np.abs(q - self._ref).max() >= DRIFT * cut:
            self._reach(q)
        p.pairs = pairs = self.pairs
        _, _, gi, gj, _ = pairs
        dxy = q[gj] - q[gi]  # [2, P]: p_j - p_i
        dx = dxy[0]
        dx -= np.rint(dx / lx) * lx  # np.round with 0 decimals is rint
        dy = dxy[1]
        r2 = dx * dx + dy * dy
        on = r2 < cut * cut
        r = np.sqrt(r2)
        R = self.radius
        y = q[1::2]
        bot = y < R
        y_top = ly - y
        top = y_top < R
        dw = np.where(bot, y, y_top)
        wall = bot | top
        if self.contact == "harmonic":
            s = 1.0 - r / cut
            s *= on  # zero off contact: then e, de vanish exactly
            e = self.half_k * s * s
            de = self.neg_k * s / cut
            d2e = self.c2 * on
            sw = 1.0 - dw / R
            sw *= wall
            ew = self.half_kw * sw * sw
            dew = self.neg_kw * sw / R
            d2w = self.c2w * wall
        else:
            e, de, d2e = linear._radial(r, cut, self.kij, self.contact, cut)
            e, de, d2e = (np.where(on, v, 0.0) for v in (e, de, d2e))
            ew, dew, d2w = linear._radial(dw, R, self.k, self.contact, cut)
            ew, dew, d2w = (np.where(wall, v, 0.0) for v in (ew, dew, d2w))
        # forces as packing.energy_and_forces: sum over i, minus the sum over j, then the walls
        g = (de * dxy / r).ravel()  # x terms of every pair, then the y terms
        # float: np.bincount of no pairs (a line-search trial flung apart) is int64, and the walls' -= then fails
        f = (np.bincount(gi.ravel(), g, 2 * n) - np.bincount(gj.ravel(), g, 2 * n)).astype(float, copy=False)
        f[1::2] -= np.where(bot, dew, -dew)
        p.gradient = -f
        p.energy = float(e[on].sum() + np.concatenate([ew[bot], ew[top]]).sum())
        p.on, p.dx, p.r, p.de, p.d2e = on, dxy, r, de, d2e
        p.bot, p.top, p.dw, p.d2w = bot, top, dw, d2w
        return p

    def hessian(self, p: Point) -> np.ndarray:
        """The dense Hessian ``[2n, 2n]`` at ``p`` (packing.hessian's, bit for bit). Kept on ``p``:
        do not modify it in place."""
        if p._hessian is None:
            nxy = p.dx / p.r  # [2, P]
            t = p.de / p.r
            d2e = p.d2e
            kd = d2e * nxy * nxy + t * (1 - nxy * nxy)  # kxx, kyy
            nx, ny = nxy
            kxy = (d2e - t) * nx * ny
            # the values in the order of ``flat``: per group (ii, jj, ij, ji) the entries xx, xy,
            # yx, yy of every pair, then the walls; ij and ji are minus ii and jj
            m = len(nx)
            vals = np.empty(16 * m + self.n)
            v = vals[:16 * m].reshape(4, 4, m)
            v[0, 0::3] = kd
            v[0, 1:3] = kxy
            v[1] = v[0]
            np.negative(v[:2], out=v[2:])
            vals[16 * m:] = p.d2w
            n2 = 2 * self.n
            p._hessian = np.bincount(p.pairs[4], vals, n2 * n2).reshape(n2, n2)
        return p._hessian

    def contacts(self, p: Point):
        """``p.contacts()``."""
        return p.contacts()
