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

Meant for n <= ``packing._ALL_PAIRS_MAX_N`` (the all-pairs list); DOF order ``x0, y0, x1, ...``.
"""
from __future__ import annotations

import functools

import numpy as np

from granwork.linear import packing as linear


@functools.lru_cache(maxsize=16)
def layout(n: int):
    """Index arrays of the all-pairs list of ``n`` disks (the pair order of ``packing.contacts``).

    Returns ``(i, j, gi, gj, flat)``: the pairs ``[P]`` (i < j); the DOF bins ``[2P]`` of their x
    then y force terms at i and at j; the flat Hessian entries ``[16 P + n]`` of
    ``packing._hessian_coo``'s value order (blocks ii, jj, ij, ji per pair, then a wall yy per
    disk), row-major in ``[2n, 2n]``.
    """
    i, j = np.triu_indices(n, 1)
    a, b = linear._BLOCK_A, linear._BLOCK_B
    ii, jj = 2 * i[:, None], 2 * j[:, None]
    rows = np.concatenate([ii + a, jj + a, ii + a, jj + a], axis=None)
    cols = np.concatenate([ii + b, jj + b, jj + b, ii + b], axis=None)
    wall = 2 * np.arange(n) + 1
    flat = np.concatenate([rows * 2 * n + cols, wall * 2 * n + wall])
    for arr in (i, j, flat):
        arr.setflags(write=False)
    gi = np.concatenate([2 * i, 2 * i + 1])
    gj = np.concatenate([2 * j, 2 * j + 1])
    gi.setflags(write=False)
    gj.setflags(write=False)
    return i, j, gi, gj, flat


class Point:
    """The contact terms of one configuration (every candidate pair, zero where not touching)."""
    __slots__ = ("packing", "q", "on", "dx", "dy", "r", "de", "d2e", "bot", "top", "dw", "d2w", "energy",
                 "gradient", "_hessian")

    def hessian(self) -> np.ndarray:
        return self.packing.hessian(self)

    def contacts(self):
        return self.packing.contacts(self)


class Packing:
    """One material's energy landscape: ``at(q)`` evaluates a configuration q ``[2n]``."""

    def __init__(self, k, diameter, lx, ly, mixing="published", contact="harmonic"):
        linear._check(mixing, contact)
        self.k = np.asarray(k, float)
        self.n = n = len(self.k)
        self.diameter, self.lx, self.ly = float(diameter), float(lx), float(ly)
        self.contact = contact
        if not ly >= diameter:  # a disk could then touch both walls; packing handles that case
            raise ValueError(f"dense.Packing needs ly >= diameter, got {ly} < {diameter}")
        self.i, self.j, self.gi, self.gj, self.flat = layout(n)
        self.kij = linear.pair_stiffness(self.k[self.i], self.k[self.j], mixing)
        self.radius = diameter / 2
        if contact == "harmonic":
            # packing._radial's curvature, per pair and per disk at a wall
            self.c2 = self.kij / (diameter * diameter)
            self.c2w = self.k / (self.radius * self.radius)

    def at(self, q: np.ndarray) -> Point:
        """Energy, gradient dE/dq ``[2n]`` (and, on demand, the Hessian) at q ``[2n]``."""
        p = Point()
        p.packing = self
        p.q = q
        p._hessian = None
        n, d, lx, ly, cut = self.n, self.diameter, self.lx, self.ly, self.diameter
        x, y = q[0::2], q[1::2]
        dx = x[self.j] - x[self.i]
        dx -= np.round(dx / lx) * lx
        dy = y[self.j] - y[self.i]
        r2 = dx * dx + dy * dy
        on = r2 < d * d
        r = np.sqrt(r2)
        k = self.kij
        R = self.radius
        bot = y < R
        top = ly - y < R
        dw = np.where(bot, y, ly - y)
        wall = bot | top
        kw = self.k
        if self.contact == "harmonic":
            s = 1.0 - r / cut
            s *= on  # zero off contact: then e, de vanish exactly
            e = 0.5 * k * s * s
            de = -k * s / cut
            d2e = self.c2 * on
            sw = 1.0 - dw / R
            sw *= wall
            ew = 0.5 * kw * sw * sw
            dew = -kw * sw / R
            d2w = self.c2w * wall
        else:
            e, de, d2e = linear._radial(r, cut, k, self.contact)
            e, de, d2e = (np.where(on, v, 0.0) for v in (e, de, d2e))
            ew, dew, d2w = linear._radial(dw, R, kw, self.contact)
            ew, dew, d2w = (np.where(wall, v, 0.0) for v in (ew, dew, d2w))
        # forces as packing.energy_and_forces: sum over i, minus the sum over j, then the walls
        g = np.concatenate([de * dx / r, de * dy / r])
        f = np.bincount(self.gi, g, 2 * n) - np.bincount(self.gj, g, 2 * n)
        f[1::2] -= np.where(bot, dew, -dew)
        p.gradient = -f
        p.energy = float(e[on].sum() + np.concatenate([ew[bot], ew[top]]).sum())
        p.on, p.dx, p.dy, p.r, p.de, p.d2e = on, dx, dy, r, de, d2e
        p.bot, p.top, p.dw, p.d2w = bot, top, dw, d2w
        return p

    def hessian(self, p: Point) -> np.ndarray:
        """The dense Hessian ``[2n, 2n]`` at ``p`` (packing.hessian's, bit for bit). Kept on ``p``:
        do not modify it in place."""
        if p._hessian is None:
            nx, ny = p.dx / p.r, p.dy / p.r
            t = p.de / p.r
            d2e = p.d2e
            kxx = d2e * nx * nx + t * (1 - nx * nx)
            kyy = d2e * ny * ny + t * (1 - ny * ny)
            kxy = (d2e - t) * nx * ny
            blk = np.stack([kxx, kxy, kxy, kyy], axis=1)
            vals = np.concatenate([blk, blk, -blk, -blk, p.d2w], axis=None)
            n2 = 2 * self.n
            p._hessian = np.bincount(self.flat, vals, n2 * n2).reshape(n2, n2)
        return p._hessian

    def contacts(self, p: Point):
        """``packing.contacts`` and ``packing._wall_contacts`` at ``p``: ``(i, j, dx, dy, r)`` and
        ``(w, d, sign)``, in their orders."""
        on = p.on
        bot, top = np.flatnonzero(p.bot), np.flatnonzero(p.top)
        w = np.concatenate([bot, top])
        sign = np.concatenate([np.ones(len(bot)), -np.ones(len(top))])
        return (self.i[on], self.j[on], p.dx[on], p.dy[on], p.r[on]), (w, p.dw[w], sign)
