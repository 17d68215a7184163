"""The linear (frequency-domain) engine: Hessian of the packing and its damped steady state.

At small drive amplitude the MD steady state is the linear response of the packing about its
relaxed positions. With the driven ports (source, inputs) prescribed and every other particle
free (mass m, viscous damping B), the complex amplitudes ``u`` (``x(t) = Im(u e^{i omega t})``)
of the free degrees of freedom solve

    (K_ff - omega^2 M + i omega B) u_f = -K_fp u_p,

K the Hessian of the potential energy. A driven port has a prescribed x (amplitude ``a e^{i phi}``)
and a fixed y, so both of its DOFs are in the prescribed set. The four input cases share one
matrix: they are four right-hand sides of one factorisation per frequency.

DOF order everywhere: ``x0, y0, x1, y1, ...`` (index ``2*i`` is x of particle i, ``2*i+1`` its y).
Positions are ``[n, 2]`` arrays (x, y); x need not be wrapped into the box (minimum image in x,
which requires ``lx > 2*diameter``). Pure numpy/scipy; no LAMMPS.
"""
from __future__ import annotations

import functools
import math

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg
from scipy.optimize import minimize
from scipy.spatial import cKDTree

from granwork.linear.law import (  # noqa: F401  (part of this module's API)
    _BLOCK_A, _BLOCK_B, _WCA_SIGMA_FACTOR, CONTACTS, MIXINGS, _check, _radial, _wca_eps, pair_stiffness,
    wca_eps_per_k)
CASES = ((0, 0), (0, 1), (1, 0), (1, 1))  # (input1, input2) bits, the published case order
_ALL_PAIRS_MAX_N = 100  # measured crossover: above it the k-d tree beats the O(n^2) pair list
_DENSE_MAX_DOF = 200  # measured crossover (10x10): above it sparse LU beats dense LAPACK
# measured (CPU, one relaxation from the lattice): 5x6 dense 2.2 ms / sparse 6.8 ms; 10x10 dense
# 138 ms / sparse 34 ms; 40x40 dense 11.3 s / sparse 0.18 s
_DENSE_NEWTON_MAX_DOF = 120
# The DOFs are numbered row by row, so the packing's matrices are banded already: SuperLU's
# natural order fills in about as little as COLAMD (520,800 against 465,760 nonzeros at 40 x 40)
# and skips the ordering, which dominated (0.05 s against 0.43 s per complex factorisation)
_ORDERING = "NATURAL"


@functools.lru_cache(maxsize=16)
def _triu(n: int):
    i, j = np.triu_indices(n, 1)
    return i, j


def contacts(pos: np.ndarray, diameter: float, lx: float, ly: float):
    """Overlapping pairs (r < diameter), minimum image in x.

    Returns ``(i, j, dx, dy, r)``, each ``[m]``, with i < j and (dx, dy) = p_j - p_i.
    ``ly`` is unused (walls are not periodic); it is accepted for a uniform signature.
    """
    pos = np.asarray(pos, float)
    n = len(pos)
    if n <= _ALL_PAIRS_MAX_N:
        i, j = _triu(n)
    else:
        # the tree wants coordinates inside [0, boxsize); y is made "periodic" with a period far
        # larger than the cutoff so that no spurious y images appear
        x = np.mod(pos[:, 0], lx)
        y = pos[:, 1] - pos[:, 1].min()
        by = (y.max() + 4 * diameter) * 2
        pts = np.column_stack([np.where(x >= lx, 0.0, x), y])
        pairs = cKDTree(pts, boxsize=[lx, by]).query_pairs(diameter, output_type="ndarray")
        if len(pairs) == 0:
            e = np.zeros(0, int)
            return e, e, np.zeros(0), np.zeros(0), np.zeros(0)
        i, j = np.sort(pairs, axis=1).T
    dx = pos[j, 0] - pos[i, 0]
    dx -= np.round(dx / lx) * lx
    dy = pos[j, 1] - pos[i, 1]
    r2 = dx * dx + dy * dy
    on = r2 < diameter * diameter
    i, j, dx, dy = i[on], j[on], dx[on], dy[on]
    return i, j, dx, dy, np.sqrt(r2[on])


def _wall_contacts(pos: np.ndarray, diameter: float, ly: float):
    """Wall contacts: particle index, distance d < R to the wall, and sign of dd/dy, each ``[w]``."""
    y = np.asarray(pos, float)[:, 1]
    radius = diameter / 2
    bot = np.flatnonzero(y < radius)
    top = np.flatnonzero(ly - y < radius)
    idx = np.concatenate([bot, top])
    d = np.concatenate([y[bot], ly - y[top]])
    sign = np.concatenate([np.ones(len(bot)), -np.ones(len(top))])
    return idx, d, sign


def contact_terms(pos, k, diameter, lx, ly, mixing="published", contact="harmonic") -> tuple:
    """Everything energy, forces and Hessian need at one point, computed once for all three.

    Returns ``(i, j, dx, dy, r, e, de, d2e, w, d, sign, ew, dew, d2w)``: the pairs of
    :func:`contacts` with their energies and first and second radial derivatives ``[m]``, and
    the wall contacts of ``_wall_contacts`` with theirs ``[w]``.
    """
    _check(mixing, contact)
    pos = np.asarray(pos, float)
    k = np.asarray(k, float)
    i, j, dx, dy, r = contacts(pos, diameter, lx, ly)
    e, de, d2e = _radial(r, diameter, pair_stiffness(k[i], k[j], mixing), contact, diameter)
    w, d, sign = _wall_contacts(pos, diameter, ly)
    ew, dew, d2w = _radial(d, diameter / 2, k[w], contact, diameter)
    return i, j, dx, dy, r, e, de, d2e, w, d, sign, ew, dew, d2w


def energy_and_forces(pos, k, diameter, lx, ly, mixing="published", contact="harmonic", terms=None):
    """Potential energy (float) and forces ``[n, 2]`` (= -dE/dpos) of the packing.

    ``terms``: :func:`contact_terms` at ``pos`` when the caller has them already.
    """
    n = len(pos)
    if terms is None:
        terms = contact_terms(pos, k, diameter, lx, ly, mixing, contact)
    i, j, dx, dy, r, e, de, _, w, _, sign, ew, dew, _ = terms
    # dE/dp_j = E'(r) n_ij, dE/dp_i = -E'(r) n_ij
    gx, gy = de * dx / r, de * dy / r
    # float: np.bincount of no contacts is int64 (as dense.Packing.at)
    fx = (np.bincount(i, gx, n) - np.bincount(j, gx, n)).astype(float, copy=False)
    fy = (np.bincount(i, gy, n) - np.bincount(j, gy, n)).astype(float, copy=False)
    fy -= np.bincount(w, dew * sign, n)
    return float(e.sum() + ew.sum()), np.column_stack([fx, fy])




def _hessian_coo(pos, k, diameter, lx, ly, mixing, contact, terms=None):
    """(rows, cols, values) of the Hessian, duplicates to be summed."""
    if terms is None:
        terms = contact_terms(pos, k, diameter, lx, ly, mixing, contact)
    i, j, dx, dy, r, _, de, d2e, w, _, _, _, _, d2w = terms
    nx, ny = dx / r, dy / r
    # block = E'' n n^T + (E'/r)(1 - n n^T); E'/r < 0 when compressed: the tangential softening
    t = de / r
    kxx = d2e * nx * nx + t * (1 - nx * nx)
    kyy = d2e * ny * ny + t * (1 - ny * ny)
    kxy = (d2e - t) * nx * ny
    blk = np.stack([kxx, kxy, kxy, kyy], axis=1)  # [m, 4] in (xx, xy, yx, yy) order
    a, b = _BLOCK_A, _BLOCK_B
    ii, jj = 2 * i[:, None], 2 * j[:, None]
    rows = np.concatenate([ii + a, jj + a, ii + a, jj + a], axis=None)
    cols = np.concatenate([ii + b, jj + b, jj + b, ii + b], axis=None)
    vals = np.concatenate([blk, blk, -blk, -blk], axis=None)
    if len(w):
        # a flat wall's normal is fixed, so it has no tangential term: yy only
        rows = np.concatenate([rows, 2 * w + 1])
        cols = np.concatenate([cols, 2 * w + 1])
        vals = np.concatenate([vals, d2w])
    return rows, cols, vals


def hessian(pos, k, diameter, lx, ly, mixing="published", contact="harmonic", terms=None) -> np.ndarray:
    """Dense Hessian d2E/dq dq, ``[2n, 2n]`` (q = x0, y0, x1, y1, ...); symmetric.

    Args: pos ``[n, 2]``; k ``[n]`` disk stiffnesses; diameter, lx, ly floats; ``terms`` as in
    :func:`energy_and_forces`.
    """
    n2 = 2 * len(pos)
    rows, cols, vals = _hessian_coo(pos, k, diameter, lx, ly, mixing, contact, terms)
    return np.bincount(rows * n2 + cols, vals, n2 * n2).reshape(n2, n2)


def hessian_sparse(pos, k, diameter, lx, ly, mixing="published", contact="harmonic"):
    """The Hessian of :func:`hessian` as a ``scipy.sparse.csr_matrix`` ``[2n, 2n]``."""
    n2 = 2 * len(pos)
    rows, cols, vals = _hessian_coo(pos, k, diameter, lx, ly, mixing, contact)
    return scipy.sparse.coo_matrix((vals, (rows, cols)), shape=(n2, n2)).tocsr()


class RelaxationFailed(RuntimeError):
    """The minimisation ended above the relaxation tolerance."""


_potrf, _potrs = scipy.linalg.get_lapack_funcs(("potrf", "potrs"), (np.zeros(1),))


@functools.lru_cache(maxsize=16)
def _translation_projector(n: int) -> np.ndarray:
    """t t^T ``[2n, 2n]`` with t the unit rigid x translation (read-only)."""
    t = np.zeros(2 * n)
    t[0::2] = 1.0 / math.sqrt(n)
    tt = np.outer(t, t)
    tt.setflags(write=False)
    return tt


def _newton(q, fun, hess, n, tol, maxiter=60):
    """Damped Newton from ``q`` [2n]; returns the minimum [2n] or None when it fails.

    Where the Hessian is not positive definite (far from the minimum) a Levenberg shift makes
    the step a descent direction; the final point must factor without shift, so a saddle is
    rejected (None) and so is a rattler's extra zero mode. The x-translation zero mode of the
    periodic box is lifted by a rank-one term, harmless since the gradient has no component
    along it.
    """
    return _descend(q, fun, lambda x, g, converged: _newton_step(hess(x), g, n, converged), tol, maxiter)


def _descend(q, fun, step_at, tol, maxiter):
    """The Newton iteration both factorisations share: ``step_at(q, g, converged)`` gives the step
    (None: the point is rejected); line-searched steps until sum |g| < ``tol``, then one last
    step onto round-off (``_last_step``). Returns the minimum or None."""
    e, g = fun(q)
    converged = False
    for _ in range(maxiter):
        step = step_at(q, g, converged)
        if step is None:
            return None
        if converged:
            return _last_step(fun, q, g, step)
        taken = _line_search(fun, q, e, g, step)
        if taken is None:
            return None
        q, e, g = taken
        converged = np.abs(g).sum() < tol
    return None


def _newton_step(h, g, n, converged, lifted=None):
    """The Newton step ``[2n]`` of ``_newton`` for Hessian h ``[2n, 2n]`` (not modified) and
    gradient g, or None where the point is rejected (see ``_newton``). ``lifted``: ``(scale,
    h + scale t t^T)`` when the caller has it (``_lift``)."""
    scale, h = _lift(h, n) if lifted is None else lifted
    shift = 0.0
    while True:
        # LAPACK's Cholesky directly (what scipy.linalg.cho_factor calls, upper triangle),
        # without the wrapper's checks: on 60 DOFs they cost as much as the factorisation
        c, info = _potrf(h + shift * np.eye(2 * n) if shift else h, lower=False, clean=False)
        if info == 0:
            break
        if info < 0:
            raise ValueError(f"potrf: illegal argument {-info}")
        if converged:
            return None
        shift = 1e-3 * scale if shift == 0.0 else 10 * shift
        if shift > 1e3 * scale:
            return None
    step, info = _potrs(c, -g, lower=False)
    if info != 0:
        raise ValueError(f"potrs: illegal argument {-info}")
    return step


def _lift(h, n):
    """(scale, h + scale t t^T): the largest |diagonal| and h with the rigid x translation lifted;
    for a stack ``[b, 2n, 2n]`` element-wise the same, matrix by matrix."""
    if h.ndim == 2:
        scale = np.abs(np.diag(h)).max()
        return scale, h + scale * _translation_projector(n)
    scale = np.abs(np.diagonal(h, axis1=1, axis2=2)).max(axis=1)
    return scale, h + scale[:, None, None] * _translation_projector(n)


def _line_search(fun, q, e, g, step):
    """(q + a step, its energy, its gradient) for the largest a in 1, 1/2, ... that lowers the
    energy enough, or None. Near the minimum the energy change drowns in round-off: there a
    lower force is enough."""
    a = 1.0
    while True:
        x = q + a * step
        e2, g2 = fun(x)
        if e2 <= e + 1e-4 * a * (g @ step) or (
                abs(e2 - e) <= 1e-10 * abs(e) and np.abs(g2).sum() < np.abs(g).sum()):
            return x, e2, g2
        a *= 0.5
        if a < 1e-8:
            return None


def _last_step(fun, q, g, step):
    """One step past the tolerance lands on round-off; kept unless it raises the force."""
    x = q + step
    g2 = fun(x)[1]
    return x if np.abs(g2).sum() <= np.abs(g).sum() else q


def _newton_sparse(q, fun, hess, n, tol, maxiter=60):
    """``_newton`` for large packings: a sparse LU in place of the dense Cholesky.

    The x-translation zero mode is removed by holding particle 0's x in the solve, then moving the
    step so its mean x is zero (what the dense version's rank-one lift gives: the centre of mass
    stays where FIRE keeps it). An indefinite Hessian gets a Levenberg shift until the step
    descends; the final point's reduced Hessian must be positive definite (its eigenvalue nearest
    zero, by shift-invert), so a saddle or a rattler is rejected (None), as by the dense version.
    """
    keep = np.arange(1, 2 * n)
    eye = scipy.sparse.identity(2 * n - 1, format="csc")

    def step_at(x, g, converged):
        h = hess(x)[keep][:, keep].tocsc()
        scale = float(np.abs(h.diagonal()).max())
        if converged:
            lam = scipy.sparse.linalg.eigsh(h, k=1, sigma=-1e-9 * scale, which="LM", return_eigenvectors=False)[0]
            if not lam > 1e-12 * scale:
                return None
        shift = 0.0
        while True:
            try:
                d = scipy.sparse.linalg.splu(h + shift * eye if shift else h, permc_spec=_ORDERING).solve(-g[keep])
                if converged or g[keep] @ d < 0:
                    break
            except RuntimeError:  # exactly singular
                pass
            if converged:
                return None
            shift = 1e-3 * scale if shift == 0.0 else 10 * shift
            if shift > 1e3 * scale:
                return None
        step = np.zeros(2 * n)
        step[keep] = d
        step[0::2] -= step[0::2].mean()
        return step

    return _descend(q, fun, step_at, tol, maxiter)


def relax(pos0, k, diameter, lx, ly, mixing="published", contact="harmonic", method="auto", tol=None):
    """Minimise the energy from ``pos0`` ``[n, 2]``; returns relaxed positions ``[n, 2]``.

    Relaxed means sum |F components| < ``tol`` (default: the published FIRE's 1e-11, per disk
    above 30 disks: ``granwork.system.model.relaxation_tolerance``); a minimisation that does not
    get there raises ``RelaxationFailed``, whichever method ran.

    ``method``:
      ``newton``: damped Newton with the analytic Hessian (a few ms for 5x6, quadratic
          convergence to round-off); raises RuntimeError if the start is outside the convex basin.
      ``lbfgs``: L-BFGS-B with tight tolerances, then Newton polish when possible (L-BFGS alone
          stalls near sum |F| ~ 1e-12 and the linear gains inherit the residual as an error).
      ``auto``: newton, falling back to lbfgs.
    Newton factors the Hessian densely up to ``_DENSE_NEWTON_MAX_DOF`` DOFs and with a sparse LU
    above (``_newton_sparse``: the same minimum to 4e-16, 0.18 s against 11 s at 40 x 40).
    From the lattice start all three land on the published FIRE minimum (to ~1e-14 for the
    materials of tests/data/relaxed_positions.json).
    """
    return relax_state(pos0, k, diameter, lx, ly, mixing, contact, method, tol)[0]


def relax_state(pos0, k, diameter, lx, ly, mixing="published", contact="harmonic", method="auto", tol=None):
    """:func:`relax`, returning ``(positions [n, 2], point)``: ``point`` is the
    ``granwork.linear.dense.Point`` at the result when the small-packing kernel ran (its
    ``hessian()`` and ``contacts()`` then come without recomputing the contacts), else None."""
    from granwork.linear import dense

    pos0 = np.asarray(pos0, float)
    k = np.asarray(k, float)
    n = len(pos0)
    if tol is None:
        tol = 1e-11 * max(1.0, n / 30)
    if method not in ("auto", "newton", "lbfgs"):
        raise ValueError(f"method must be auto, newton or lbfgs, got {method!r}")
    _check(mixing, contact)

    if 2 * n <= _DENSE_NEWTON_MAX_DOF and n <= _ALL_PAIRS_MAX_N and ly >= diameter:
        # the same functions through the per-lattice index arrays (bit-identical, a third of the calls)
        kernel = dense.Packing(k, diameter, lx, ly, mixing, contact)
        seen: list = []  # the last two points: Newton's result is one of them

        def point(q):
            key = q.tobytes()  # cheaper than array_equal; a -0.0 only costs a recomputation
            for kp in seen:
                if kp[0] == key:
                    return kp[1]
            seen.insert(0, (key, kernel.at(q.copy())))
            del seen[2:]
            return seen[0][1]

        def fun(q):
            p = point(q)
            return p.energy, p.gradient

        def hess(q):
            return point(q).hessian()

        def finish(q):
            return q.reshape(n, 2), point(q)

        return _minimise(pos0, fun, hess, _newton, n, tol, method, finish)

    last = [None, None]  # the terms of the last point: Newton takes the Hessian where the line search stopped

    def terms_at(q):
        if last[0] is None or not np.array_equal(last[0], q):
            last[0], last[1] = q.copy(), contact_terms(q.reshape(n, 2), k, diameter, lx, ly, mixing, contact)
        return last[1]

    def fun(q):
        e, f = energy_and_forces(q.reshape(n, 2), k, diameter, lx, ly, mixing, contact, terms_at(q))
        return e, -f.ravel()

    def hess(q):
        return hessian(q.reshape(n, 2), k, diameter, lx, ly, mixing, contact, terms_at(q))

    if 2 * n <= _DENSE_NEWTON_MAX_DOF:
        newton = _newton
    else:
        def newton(q, fun, _hess, n, tol, maxiter=60):
            return _newton_sparse(q, fun, lambda x: hessian_sparse(x.reshape(n, 2), k, diameter, lx, ly,
                                                                   mixing, contact), n, tol, maxiter)
    return _minimise(pos0, fun, hess, newton, n, tol, method, lambda q: (q.reshape(n, 2), None))


def _minimise(pos0, fun, hess, newton, n, tol, method, finish):
    """relax()'s strategy: Newton, else (auto, lbfgs) L-BFGS-B with a Newton polish; checked."""
    if method in ("auto", "newton"):
        q = newton(pos0.ravel().copy(), fun, hess, n, tol)
        if q is not None:
            return finish(q)
        if method == "newton":
            raise RelaxationFailed("Newton relaxation left the convex basin; use method='lbfgs'")
    res = minimize(fun, pos0.ravel(), jac=True, method="L-BFGS-B",
                   options=dict(maxiter=100_000, maxcor=50, ftol=1e-30, gtol=1e-16))
    q = res.x
    polished = newton(q.copy(), fun, hess, n, tol, maxiter=5)
    if polished is not None:
        q = polished
    residual = float(np.abs(fun(q)[1]).sum())
    if not residual < tol:
        raise RelaxationFailed(f"relaxation did not converge (sum |F| {residual:.3g} >= {tol:.3g})")
    return finish(q)


def _dof_vector(value, n: int) -> np.ndarray:
    """A per-particle scalar or ``[n]`` array expanded to the ``[2n]`` DOFs."""
    v = np.asarray(value, float)
    return np.full(2 * n, float(v)) if v.ndim == 0 else np.repeat(v, 2)


def _port_dofs(ports, n2: int):
    """(ports ``[p]`` as given, the other DOFs ascending)."""
    ports = np.asarray(ports, int).ravel()
    if len(set(ports.tolist())) != len(ports):
        raise ValueError(f"ports must be distinct, got {ports.tolist()}")
    keep = np.ones(n2, bool)
    keep[2 * ports] = False
    keep[2 * ports + 1] = False
    return ports, np.flatnonzero(keep)


class _Solver:
    """Factorises (K_ff - w^2 M + i w B) once and solves for any number of port drives."""

    def __init__(self, H, mass, damping, omega, ports):
        self.sparse = scipy.sparse.issparse(H)
        n2 = H.shape[0]
        self.n2 = n2
        self.ports, self.free = _port_dofs(ports, n2)
        m = _dof_vector(mass, n2 // 2)[self.free]
        b = _dof_vector(damping, n2 // 2)[self.free]
        diag = -omega * omega * m + 1j * omega * b
        if self.sparse:
            H = H.tocsr()
            hff = H[self.free][:, self.free]
            self.hfp = H[self.free][:, 2 * self.ports].toarray()  # only x of a port moves
            a = (hff + scipy.sparse.diags(diag)).tocsc().astype(complex)
            self.lu = scipy.sparse.linalg.splu(a, permc_spec=_ORDERING)
        else:
            H = np.asarray(H)
            a = H[np.ix_(self.free, self.free)] + np.diag(diag)
            self.hfp = H[np.ix_(self.free, 2 * self.ports)]
            self.lu = None
            self.a = a

    def solve(self, port_amplitudes) -> np.ndarray:
        """``port_amplitudes`` complex ``[p, c]`` -> complex DOF amplitudes ``[2n, c]``."""
        up = np.asarray(port_amplitudes, complex)
        rhs = -(self.hfp @ up)
        uf = self.lu.solve(rhs) if self.sparse else np.linalg.solve(self.a, rhs)
        u = np.zeros((self.n2, up.shape[1]), complex)
        u[self.free] = uf
        u[2 * self.ports] = up
        return u


def steady_state(H, mass, damping, omega, ports, port_amplitudes) -> np.ndarray:
    """Complex steady-state amplitudes of all DOFs, ``[2n]`` (or ``[2n, c]``).

    Args:
        H: Hessian ``[2n, 2n]``, dense ndarray or scipy sparse (sparse LU is used then).
        mass, damping: scalar or per-particle ``[n]``.
        omega: angular drive frequency.
        ports: driven particle indices ``[p]``; their y is held, their x prescribed.
        port_amplitudes: complex x amplitudes ``a_p e^{i phi_p}`` ``[p]``, or ``[p, c]`` for c
            drive cases solved from one factorisation.
    The physical motion is ``x(t) = Im(u e^{i omega t})`` so a drive ``a sin(omega t + phi)`` has
    ``u = a e^{i phi}``; ``|u|`` is the amplitude.
    """
    up = np.asarray(port_amplitudes, complex)
    u = _Solver(H, mass, damping, omega, ports).solve(up.reshape(len(up), -1))
    return u[:, 0] if up.ndim == 1 else u


@functools.lru_cache(maxsize=64)
def _case_amplitudes(amplitude: float, phase: float) -> np.ndarray:
    """Port amplitudes ``[3, 4]`` (source, input1, input2) x cases 00, 01, 10, 11 (read-only).

    ``phase`` is the phase of input 2 against input 1 and the source (granwork.system.model.Model).
    """
    bits = np.array(CASES, float).T  # [2, 4]
    up = np.vstack([np.full(4, amplitude), amplitude * bits[0],
                    amplitude * bits[1] * np.exp(1j * phase)]).astype(complex)
    up.setflags(write=False)
    return up


def steady_state_cases(H, mass, damping, omegas, source, input1, input2, amplitude=1e-3,
                       phase=0.0) -> np.ndarray:
    """Every particle's complex (x, y) response for the four input cases and each frequency.

    Returns complex ``[n_omega, 4, n, 2]`` (cases 00, 01, 10, 11; last axis x, y). The source
    always carries ``amplitude``; an input carries ``amplitude`` for a 1 and is held fixed for
    a 0. One factorisation per frequency.
    """
    omegas = np.atleast_1d(np.asarray(omegas, float))
    up = _case_amplitudes(amplitude, phase)
    ports = [source, input1, input2]
    n = H.shape[0] // 2
    if not isinstance(H, np.ndarray) and scipy.sparse.issparse(H):
        out = np.empty((len(omegas), 4, n, 2), complex)
        for w, omega in enumerate(omegas):
            out[w] = _Solver(H, mass, damping, omega, ports).solve(up).T.reshape(4, n, 2)
        return out
    # dense: _Solver's arithmetic (bit for bit) with the blocks taken once for every frequency
    ports, free = _free_dofs(2 * n, (int(source), int(input1), int(input2)))
    hf = np.asarray(H, float).take(free, axis=0)  # the free rows [nf, 2n], C order
    nf = len(free)
    hff = hf.take(free, axis=1)
    rhs = -(hf.take(2 * ports, axis=1) @ up)  # [nf, 3] @ [3, 4]: only x of a port moves
    # a scalar mass or damping is the same number on every free DOF (what _dof_vector repeats)
    m = np.full(nf, float(mass)) if np.ndim(mass) == 0 else _dof_vector(mass, n)[free]
    b = np.full(nf, float(damping)) if np.ndim(damping) == 0 else _dof_vector(damping, n)[free]
    out = np.zeros((len(omegas), 4, 2 * n), complex)  # [w, case, DOF]; a port's y stays 0
    out[:, :, 2 * ports] = up.T
    for w, omega in enumerate(omegas):
        a = hff.astype(complex)
        a.reshape(-1)[:: nf + 1] += -omega * omega * m + 1j * omega * b
        out[w][:, free] = np.linalg.solve(a, rhs).T
    return out.reshape(len(omegas), 4, n, 2)


@functools.lru_cache(maxsize=4096)
def _free_dofs(n2: int, ports: tuple):
    """(ports ``[3]`` as given, the free DOFs ascending), read-only. Small (a few hundred bytes at
    5 x 6), so every port triple of an evolution stays cached (756 on 5 x 6)."""
    ports, free = _port_dofs(ports, n2)
    ports.setflags(write=False)
    free.setflags(write=False)
    return ports, free


def _hessian_auto(pos, k, diameter, lx, ly, mixing, contact):
    if 2 * len(pos) > _DENSE_MAX_DOF:
        return hessian_sparse(pos, k, diameter, lx, ly, mixing, contact)
    return hessian(pos, k, diameter, lx, ly, mixing, contact)


def linear_gain_maps(pos, k, diameter, lx, ly, source, input1, input2, omega, amplitude=1e-3,
                     phase=0.0, damping=1.0, mass=1.0, mixing="published",
                     contact="harmonic") -> np.ndarray:
    """Gain of every particle taken as the output: ``[4, n]`` (``[n_omega, 4, n]`` for an array
    ``omega``). Gain = |u_x| / (a_src + a_in1 + a_in2), the published denominator; the driven
    ports themselves show their drive amplitude over that sum.

    ``pos`` must be relaxed (see :func:`relax`); the linear response is about that state.
    """
    H = _hessian_auto(pos, k, diameter, lx, ly, mixing, contact)
    u = steady_state_cases(H, mass, damping, omega, source, input1, input2, amplitude, phase)
    denom = amplitude * (1.0 + np.array([b1 + b2 for b1, b2 in CASES], float))  # [4]
    g = np.abs(u[..., 0]) / denom[:, None]
    return g[0] if np.ndim(omega) == 0 else g


def linear_gains(pos, k, diameter, lx, ly, source, input1, input2, output, omega,
                 amplitude=1e-3, phase=0.0, damping=1.0, mass=1.0, mixing="published",
                 contact="harmonic") -> np.ndarray:
    """Gains ``[4]`` in case order 00, 01, 10, 11 (``[n_omega, 4]`` for an array ``omega``).

    Same arguments as :func:`linear_gain_maps` plus the ``output`` particle index. The
    amplitude cancels in linear response; it is accepted so calls mirror the MD engine.
    """
    return linear_gain_maps(pos, k, diameter, lx, ly, source, input1, input2, omega, amplitude,
                            phase, damping, mass, mixing, contact)[..., output]


def opening_amplitude(pos, diameter, lx, ly, u, amplitude, contacts_at=None) -> np.ndarray:
    """Drive amplitude at which the linear response first opens a contact (pair or wall).

    ``u`` complex ``[..., n, 2]`` is a response computed with drive ``amplitude`` (e.g. one case
    of :func:`steady_state_cases`); returns ``[...]``. Linear theory is exact for harmonic
    contacts only while every contact stays closed, so this is the validity limit of the linear
    engine: against converged MD the gains stay within ~0.5% below it and typically break away
    by a few % at 1.1-1.5 times it (scratch study on the reference materials).
    ``contacts_at``: ``(contacts(...), _wall_contacts(...))`` at ``pos`` when the caller has them.
    """
    pos = np.asarray(pos, float)
    if contacts_at is None:
        contacts_at = contacts(pos, diameter, lx, ly), _wall_contacts(pos, diameter, ly)
    return opening_amplitude_of(u, amplitude, opening_terms(diameter, *contacts_at))


def opening_terms(diameter, pairs, walls) -> tuple:
    """What :func:`opening_amplitude` needs of the contacts (``contacts`` and ``_wall_contacts``
    at the packing): ``(i, j, nx, ny, gaps, w)``, the pairs ``[m]`` with their unit normals, the
    gaps ``[m + w]`` of the pairs then the walls, and the wall-contact disks ``[w]``."""
    (i, j, dx, dy, r), (w, d, _) = pairs, walls
    return i, j, dx / r, dy / r, np.concatenate([diameter - r, diameter / 2 - d]), w


def opening_amplitude_of(u, amplitude, terms) -> np.ndarray:
    """:func:`opening_amplitude` from its ``opening_terms``: ``[...]`` for u ``[..., n, 2]``."""
    i, j, nx, ny, gap, w = terms
    u = np.asarray(u) / amplitude
    du = u[..., j, :] - u[..., i, :]
    dr = np.abs(du[..., 0] * nx + du[..., 1] * ny)  # overlap change per unit drive
    change = np.concatenate([dr, np.abs(u[..., w, 1])], axis=-1)
    with np.errstate(divide="ignore"):
        return np.min(gap / change, axis=-1)


def normal_modes(H, mass=1.0, free_mask=None) -> np.ndarray:
    """Angular frequencies of the free block, sorted ascending, ``[f]``.

    Eigenvalues lambda of M^-1/2 H_ff M^-1/2; returned as sign(lambda) sqrt(|lambda|) so an
    unstable (negative-curvature) direction shows up as a negative frequency instead of being
    hidden. ``free_mask``: boolean ``[2n]`` over DOFs or ``[n]`` over particles (both DOFs of
    a particle), None for all free. Dense eigensolver: meant for spectra of small systems.
    """
    H = H.toarray() if scipy.sparse.issparse(H) else np.asarray(H)
    n2 = H.shape[0]
    if free_mask is None:
        free = np.arange(n2)
    else:
        mask = np.asarray(free_mask, bool)
        free = np.flatnonzero(np.repeat(mask, 2) if len(mask) == n2 // 2 else mask)
    s = 1.0 / np.sqrt(_dof_vector(mass, n2 // 2)[free])
    lam = scipy.linalg.eigvalsh(s[:, None] * H[np.ix_(free, free)] * s[None, :])
    return np.sort(np.sign(lam) * np.sqrt(np.abs(lam)))


def max_stable_dt(H, mass=1.0, free_mask=None) -> float:
    """Velocity-Verlet stability limit 2/omega_max of the (undamped) free block.

    With ``free_mask=None`` the full Hessian is used, which is conservative: by eigenvalue
    interlacing its top frequency bounds that of any free block.
    """
    return 2.0 / normal_modes(H, mass, free_mask)[-1]
