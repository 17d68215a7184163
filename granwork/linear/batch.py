"""Many small packings relaxed together, each bit for bit as if alone.

On a 5 x 6 lattice a relaxation is ~5 Newton iterations of a few dozen numpy calls on 435
pairs: call overhead, not arithmetic. Stacking the materials of a generation ``[b, ...]``
shares every call among them. Each material's numbers are those of
``packing.relax_state`` with the kernel of ``granwork.linear.dense`` (the same expressions
element by element, ``np.bincount`` with per-material offsets so each sum runs in the same
order, the scalar reductions and the factorisations done per material, and the same Newton
decisions through ``packing._newton_step``), so a result does not depend on which materials
shared the batch: serial, workers and a resumed run see the same bits.

Harmonic contacts only (the WCA law goes through ``pow``, whose vector and scalar code paths
need not agree to the last bit); the all-pairs list (n <= ``packing._ALL_PAIRS_MAX_N``).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse

from granwork.linear import dense, packing as linear


class _Stack:
    """The dense kernel's energy, gradient and Hessian for ``b`` materials of one lattice."""

    def __init__(self, ks: np.ndarray, diameter: float, lx: float, ly: float, mixing: str,
                 reference: np.ndarray | None = None, drift: float = dense.DRIFT):
        """``reference`` ``[b, 2n]``: every material's first reference of the pair selection (the
        configurations its later calls stay within ``drift`` diameters of), else its first call's;
        a reference moves when a configuration drifts further."""
        linear._check(mixing, "harmonic")
        ks = np.asarray(ks, float)
        self.b, self.n = ks.shape
        if not ly >= diameter:
            raise ValueError(f"batch relaxation needs ly >= diameter, got {ly} < {diameter}")
        self.diameter, self.lx, self.ly, self.radius = float(diameter), float(lx), float(ly), diameter / 2
        self._layout = dense.layout(self.n)
        i, j = self._layout[:2]
        # as dense.Packing, per material (element-wise, so row by row the same numbers)
        kij = linear.pair_stiffness(ks[:, i], ks[:, j], mixing)
        self._per_pair = (0.5 * kij, -kij, kij / (diameter * diameter))
        self.half_kw, self.neg_kw, self.c2w = 0.5 * ks, -ks, ks / (self.radius * self.radius)
        self.drift = float(drift)
        self._ref = np.full((self.b, 2 * self.n), np.inf)  # per material, as dense.Packing
        self._bins = None  # set with the pair selection (_reach)
        if reference is not None:
            self._reach(np.arange(self.b), np.asarray(reference, float))

    def _kept(self, keep: np.ndarray):
        """The kept DOFs' Hessian entries (row-major ``[k, k]``) as signed sums of each pair's three
        distinct terms (xx, yy, xy of its 2 x 2 block, ``3p + 0, 1, 2``) and each disk's wall yy
        (``3P + disk``), the entries outside ``keep`` left out: (the entries of one term
        ``[s]``, that term ``[s]``, its sign ``[s]``; the entries of several ``[u]``, csr ``[u, 3P + n]``
        of their sums). Most entries (a pair's ij block) have one term."""
        key = keep.tobytes()  # reset by _reach when the pair selection moves
        if getattr(self, "_kept_key", None) != key:
            n2, kk, m = 2 * self.n, len(keep), self.i.size
            pos = np.full(n2, -1)
            pos[keep] = np.arange(kk)
            r, c = pos[self.flat // n2], pos[self.flat % n2]
            ok = (r >= 0) & (c >= 0)
            # the layout's entries [group ii, jj, ij, ji][xx, xy, yx, yy][pair], then the walls
            term = np.empty((4, 4, m), int)
            term[:, 0], term[:, 3], term[:, 1], term[:, 2] = (3 * np.arange(m) + t for t in (0, 1, 2, 2))
            sign = np.repeat([1.0, 1.0, -1.0, -1.0], 16 * m // 4)
            terms = np.concatenate([term.ravel(), 3 * m + np.arange(self.n)])
            signs = np.concatenate([sign, np.ones(self.n)])
            op = scipy.sparse.csr_matrix((signs[ok], ((r * kk + c)[ok], terms[ok])), shape=(kk * kk, 3 * m + self.n))
            op.sum_duplicates()
            count = np.diff(op.indptr)
            one, several = np.flatnonzero(count == 1), np.flatnonzero(count > 1)
            self._kept_op = (one, op.indices[op.indptr[one]], op.data[op.indptr[one]], several, op[several])
            self._kept_key = key
        return self._kept_op

    def _reach(self, rows: np.ndarray, q: np.ndarray) -> None:
        """Move the references of the materials that drifted (``self.drift``) and evaluate every
        pair within reach of any reference (a superset of each material's own)."""
        ref = self._ref if self.b == 1 else self._ref[rows]  # one material: broadcast, not gathered
        drifted = np.abs(q - ref).max(axis=1) >= self.drift * self.diameter
        if not drifted.any():
            return
        self._ref[rows[drifted]] = q[drifted]
        _, _, gi, gj, _ = self._layout
        sel = np.flatnonzero(dense.within_reach(self._ref, gi, gj, self.lx, self.diameter, self.drift).any(axis=0))
        self.i, self.j, self.gi, self.gj, self.flat = dense.select(sel, *self._layout)
        self.half_k, self.neg_k, self.c2 = (v[:, sel] for v in self._per_pair)
        self._kept_key = None
        self._bins = None  # (rows, their bincount bins) for this pair selection

    def _bins_of(self, b: int):
        """(force bins of the i and j terms ``[b * 2P]``, Hessian bins ``[b * (16P + n)]``) of b
        stacked rows: each row's bins offset by its place in the stack. Kept for the most rows
        asked so far; fewer rows take the leading part (rows 0..b-1 have the same offsets)."""
        if self._bins is None or self._bins[0] < b:
            n2 = 2 * self.n
            off = (n2 * np.arange(b))[:, None]
            self._bins = (b, (self.gi.reshape(1, -1) + off).ravel(), (self.gj.reshape(1, -1) + off).ravel(),
                          (self.flat.reshape(1, -1) + (n2 * n2 * np.arange(b))[:, None]).ravel())
        _, bi, bj, bh = self._bins
        return bi[:b * self.gi.size], bj[:b * self.gj.size], bh[:b * self.flat.size]

    def at(self, rows: np.ndarray, q: np.ndarray, lift: bool = True, keep: np.ndarray | None = None,
           hessian: bool = True):
        """(energies [r], gradients [r, 2n], the Hessians lifted as ``packing._lift``'s: r pairs
        (scale, [2n, 2n])) of materials ``rows`` at q ``[r, 2n]``. ``lift`` False: the Hessians
        ``[r, 2n, 2n]`` themselves in place of the lifted pairs, and no energies (None): what harmonic
        balance needs at the samples of an orbit, which its ports hold (no zero mode to lift);
        with ``keep`` (ascending DOF indices ``[k]``) only their rows and columns, ``[r, k, k]``
        (the same terms, without assembling the rest: the full Hessian's entries to round-off,
        each row's bits independent of the rows beside it)."""
        n, lx, ly, cut, R = self.n, self.lx, self.ly, self.diameter, self.radius
        b = len(rows)
        self._reach(rows, q)
        n2 = 2 * n
        dxy = q[:, self.gj] - q[:, self.gi]  # [r, 2, P]
        dx = dxy[:, 0]
        dx -= np.rint(dx / lx) * lx
        dy = dxy[:, 1]
        r2 = dx * dx + dy * dy
        on = r2 < cut * cut
        r = np.sqrt(r2)
        y = q[:, 1::2]
        bot = y < R
        y_top = ly - y
        top = y_top < R
        dw = np.where(bot, y, y_top)
        wall = bot | top
        s = 1.0 - r / cut
        s *= on
        # one material's constants broadcast over its rows (harmonic balance's samples), not gathered
        pick = slice(None) if self.b == 1 else rows
        de = self.neg_k[pick] * s / cut
        d2e = self.c2[pick] * on
        sw = 1.0 - dw / R
        sw *= wall
        dew = self.neg_kw[pick] * sw / R
        d2w = self.c2w[pick] * wall
        rb = r[:, None, :]
        g = (de[:, None, :] * dxy / rb).reshape(b, -1)
        bin_i, bin_j, bin_h = self._bins_of(b)
        f = (np.bincount(bin_i, g.ravel(), b * n2) - np.bincount(bin_j, g.ravel(), b * n2)).reshape(b, n2)
        f[:, 1::2] -= np.where(bot, dew, -dew)
        energy = None if not lift else _energies(self.half_k[pick] * s * s, on, self.half_kw[pick] * sw * sw, bot, top)
        if not hessian:  # forces only (harmonic balance's residual where no step follows)
            return energy, -f, None, None
        # the Hessian, as dense.Packing.hessian
        nxy = dxy / rb
        t = de / r
        kd = d2e[:, None, :] * nxy * nxy + t[:, None, :] * (1 - nxy * nxy)
        kxy = (d2e - t) * nxy[:, 0] * nxy[:, 1]
        m = r.shape[1]
        if keep is not None:
            terms = np.empty((b, 3 * m + n))
            terms[:, 0:3 * m:3], terms[:, 1:3 * m:3], terms[:, 2:3 * m:3] = kd[:, 0], kd[:, 1], kxy
            terms[:, 3 * m:] = d2w
            (one, term, sign, several, sums), kk = self._kept(keep), len(keep)
            # the entries of one term copied (a product by +-1, exact), the rest (the diagonal
            # blocks, a sixth) by a sparse product: 3.1 -> 0.55 ms for 256 samples of a 5 x 6
            # packing against one bincount over all 16P + n entries (its 6 MB [b, k*k] output,
            # mostly zeros, zeroed and then scattered into), 1.2 ms for a sparse product of all
            hess = np.zeros((b, kk * kk))
            hess[:, one] = terms[:, term] * sign
            hess[:, several] = (sums @ terms.T).T
            return energy, -f, hess.reshape(b, kk, kk), None
        vals = np.empty((b, 16 * m + n))
        v = vals[:, :16 * m].reshape(b, 4, 4, m)
        v[:, 0, 0::3] = kd
        v[:, 0, 1:3] = kxy[:, None, :]
        v[:, 1] = v[:, 0]
        np.negative(v[:, :2], out=v[:, 2:])
        vals[:, 16 * m:] = d2w
        hess = np.bincount(bin_h, vals.ravel(), b * n2 * n2).reshape(b, n2, n2)
        if not lift:
            return energy, -f, hess, None
        scale, lifted = linear._lift(hess, n)
        pairs = (self.i, self.j, self.gi, self.gj, self.flat)

        def point(a: int, qa: np.ndarray) -> dense.Point:
            """Row a as the dense kernel's point (its Hessian and contacts, for the drive)."""
            p = dense.Point()
            p.packing, p.q, p.pairs, p.energy, p.gradient, p._hessian = None, qa, pairs, energy[a], -f[a], hess[a]
            p.on, p.dx, p.r, p.de, p.d2e = on[a], dxy[a], r[a], de[a], d2e[a]
            p.bot, p.top, p.dw, p.d2w = bot[a], top[a], dw[a], d2w[a]
            return p

        return energy, -f, list(zip(scale, lifted)), point


def _energies(e, on, ew, bot, top) -> np.ndarray:
    """Per row a, ``float(e[a][on[a]].sum() + np.concatenate([ew[a][bot[a]], ew[a][top[a]]]).sum())``
    as dense.Packing.at sums it: the same runs of contacts (pairs in order; bottom wall, then top)
    summed as contiguous arrays, cut out of one compress of every row (numpy's pairwise sum of a
    run does not depend on where the run starts in memory)."""
    pairs = e[on]  # row-major: row 0's contacts, then row 1's, ...
    walls = np.stack([ew, ew], axis=1)[np.stack([bot, top], axis=1)]  # per row: bottom, then top
    ends = np.cumsum(on.sum(axis=1)).tolist()
    wends = np.cumsum(bot.sum(axis=1) + top.sum(axis=1)).tolist()
    total = np.add.reduce  # what ndarray.sum calls, without the method's wrapping
    out = [0.0] * len(ends)
    s = ws = 0
    for a, (t, wt) in enumerate(zip(ends, wends)):
        out[a] = total(pairs[s:t]) + total(walls[ws:wt])
        s, ws = t, wt
    return np.array(out, float)


def relax_many(starts, ks, diameter, lx, ly, mixing="published", tol=None, maxiter=60) -> list:
    """Damped Newton (``packing._newton``) from each start ``[b, n, 2]`` for stiffnesses ``ks``
    ``[b, n]``, harmonic contacts: a list of b ``(relaxed positions [n, 2], dense.Point there)``,
    ``(None, None)`` where Newton fails (the caller then takes ``packing.relax``'s fallbacks)."""
    starts = np.asarray(starts, float)
    b, n = starts.shape[:2]
    if tol is None:
        tol = 1e-11 * max(1.0, n / 30)
    stack = _Stack(ks, diameter, lx, ly, mixing)
    q = starts.reshape(b, 2 * n).copy()
    e, g, h, point = stack.at(np.arange(b), q)
    # sum |g| of each current point: the row sums of a stack are each row's own sum (pairwise,
    # along the contiguous axis), taken once per evaluation instead of once per test
    gs = np.abs(g).sum(axis=1).tolist()
    q, e, g = list(q), list(e), list(g)
    here = [(point, a) for a in range(b)]  # where each material's current point was evaluated
    converged = [False] * b
    iters = [0] * b
    out: list = [(None, None)] * b
    active = list(range(b))
    while active:
        # one Newton step per active material, then its trial points evaluated together
        trial, kind, steps, alpha = [], [], {}, {}
        for a in active:
            if iters[a] == maxiter:
                continue
            iters[a] += 1
            step = linear._newton_step(None, g[a], n, converged[a], lifted=h[a])
            if step is None:
                continue
            steps[a] = step
            if converged[a]:
                trial.append((a, q[a] + step))
                kind.append("last")
            else:
                alpha[a] = 1.0
                trial.append((a, q[a] + 1.0 * step))
                kind.append("search")
        active = []
        while trial:
            rows = np.array([a for a, _ in trial])
            e2, g2, h2, point = stack.at(rows, np.array([x for _, x in trial]))
            gs2 = np.abs(g2).sum(axis=1).tolist()
            again, again_kind = [], []
            for row, ((a, x), kd, ea, ga, ha, gsa) in enumerate(zip(trial, kind, e2, g2, h2, gs2)):
                if kd == "last":  # packing._last_step
                    if gsa <= gs[a]:
                        out[a] = (x.reshape(n, 2), point(row, x))
                    else:
                        out[a] = (q[a].reshape(n, 2), here[a][0](here[a][1], q[a]))
                    continue
                # packing._line_search
                s, al = steps[a], alpha[a]
                if ea <= e[a] + 1e-4 * al * (g[a] @ s) or (
                        abs(ea - e[a]) <= 1e-10 * abs(e[a]) and gsa < gs[a]):
                    q[a], e[a], g[a], h[a], gs[a] = x, float(ea), ga, ha, gsa
                    here[a] = (point, row)
                    converged[a] = gsa < tol
                    active.append(a)
                    continue
                al *= 0.5
                if al < 1e-8:
                    continue
                alpha[a] = al
                again.append((a, q[a] + al * s))
                again_kind.append("search")
            trial, kind = again, again_kind
        active.sort()
    return out
