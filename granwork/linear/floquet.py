"""Floquet stability of a periodic orbit: the monodromy matrix of the variational equation
about it over one period, and its multipliers.

About an orbit x*(t) of m x'' + B x' = F(x) (period T = 2 pi / omega) a small departure y obeys

    m y'' + B y' + K(t) y = 0,    K(t) the tangent stiffness -dF/dx along the orbit,

and after one period (y, y') -> M (y, y'), M the monodromy matrix ``[2nf, 2nf]``. The orbit is
stable where every multiplier (eigenvalue of M) is inside the unit circle. With y = exp(-g t) u,
g = B / 2m, the damping drops out: u'' + (K(t)/m - g^2) u = 0 is Hamiltonian (K symmetric), its
multipliers come in pairs (lambda, 1/lambda), and those of the damped equation are exp(-g T)
lambda. A symplectic scheme keeps that structure exactly, so an elliptic multiplier has
|lambda| = 1 to round-off whatever the step: an underdamped mode's multiplier stays at exp(-g T)
in modulus, and the largest one rises above it through a parametric resonance, or where a mode
is soft or overdamped (k/m <= g^2: |lambda| > 1 without any resonance; at k = 0 a multiplier of
1). Here: velocity Verlet (Stormer) on u, the tangent at the samples, linear between them, each
sample interval cut into steps short enough for the stiffest mode (``STEP_OMEGA``; the scheme is
unstable beyond h sqrt(lambda_max) = 2). The bound of :func:`largest_multiplier` is from above
for the discretised monodromy, not for the equation.

numpy (and scipy.sparse for large tangents); no packing, no orbit object.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.sparse

# the largest |multiplier| from the orbit's own tangent samples (64 a period at 8 harmonics)
# against 512: at most 0.024 off (3.0% of it) on the 186 orbit starts of the accuracy study's
# materials at omega 10 and 20, 0.050 on 766 of a random population (one orbit, 0.792 against
# 0.742; the others within 0.016; docs/history/accuracy.md); an orbit above 1 - this there is
# checked on a finer tangent (orbit._confirmed_multiplier)
MULTIPLIER_ERROR = 0.05
SQUARINGS = 10  # spectral_radius_bound's k = 1024: sqrt(108) kappa = 1e3 overstates it by 0.7%
# h sqrt(lambda_max) at most this (lambda_max bounded by Gershgorin over the samples): one step a
# sample at omega 10 and 20 on the 5 x 6 packings (0.31-0.62 there), more below (omega 1: 21)
STEP_OMEGA = 0.7
REAL_TOL = 1e-9  # a multiplier with |Im| below this share of its modulus is real (a flip where negative)


def _undamped(tangent: np.ndarray, omega: float, mass: float, damping: float, substeps: int = 1):
    """(the monodromy of u = exp(g t) y over T ``[2nf, 2nf]``, g T): :func:`monodromy` before
    its factor exp(-g T), which can underflow where the damping is large against the period."""
    K = np.asarray(tangent, float)
    if K.ndim != 3 or K.shape[1] != K.shape[2]:
        raise ValueError(f"tangent must be [N, nf, nf], got shape {K.shape}")
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    if not (omega > 0 and mass > 0 and damping >= 0):
        raise ValueError(f"omega and mass must be > 0 and damping >= 0, got {omega}, {mass}, {damping}")
    if not np.all(np.isfinite(K)):
        raise ValueError("tangent has non-finite entries")
    N, nf, _ = K.shape
    T = 2 * math.pi / omega
    g = damping / (2 * mass)
    Am = K / mass  # u'' = -(K(t)/m - g^2) u, the g^2 on the diagonal
    idx = np.arange(nf)
    Am[:, idx, idx] -= g * g
    lam = float(np.abs(Am).sum(axis=2).max())  # >= every |eigenvalue| of every sample (Gershgorin)
    substeps = max(substeps, math.ceil(T / N * math.sqrt(lam) / STEP_OMEGA))
    h = T / (N * substeps)
    # (u, u') at t = 0 from (y, y'): u = y, u' = y' + g y; every column one initial condition
    U = np.zeros((nf, 2 * nf))
    V = np.zeros((nf, 2 * nf))
    U[idx, idx] = 1.0
    V[idx, idx] = g
    V[idx, nf + idx] = 1.0
    sparse = _SparseSamples(Am) if nf >= SPARSE_MIN_DOF else None

    def tangent_at(i: int, w: float):
        """The matrix at sample i, or w of the way to sample i + 1 (K linear between samples)."""
        if sparse is not None:
            return sparse.at(i % N, (i + 1) % N, w)
        return Am[i % N] if w == 0 else (1 - w) * Am[i % N] + w * Am[(i + 1) % N]

    # velocity Verlet, the half kicks of consecutive steps merged (leapfrog)
    V -= 0.5 * h * (tangent_at(0, 0.0) @ U)
    steps = N * substeps
    for k in range(1, steps + 1):
        U += h * V
        s, j = divmod(k, substeps)
        V -= (0.5 if k == steps else 1.0) * h * (tangent_at(s, j / substeps) @ U)
    # back to (y, y') at T: y = exp(-g T) u, y' = exp(-g T) (u' - g u)
    return np.vstack([U, V - g * U]), g * T


# from this many DOFs the leapfrog's products take the tangent as a sparse matrix (its pattern
# the union of every sample's nonzeros): a DOF touches a handful of neighbours, so at 10 x 10 (194
# free DOFs, 7% of the entries nonzero) a monodromy took 162 ms dense, 8 of them 1.3 of an opening
# material's 2 s; at 5 x 6 (54 DOFs, a third nonzero) the dense BLAS product is the faster
SPARSE_MIN_DOF = 120


class _SparseSamples:
    """The samples' matrices ``[N, nf, nf]`` as csr matrices of one pattern (every sample's
    nonzeros and the diagonal), each made when the leapfrog asks for it."""

    def __init__(self, Am: np.ndarray):
        N, nf, _ = Am.shape
        mask = np.any(Am != 0, axis=0)
        mask[np.arange(nf), np.arange(nf)] = True
        rows, cols = np.nonzero(mask)  # row-major: the csr order
        self.shape = (nf, nf)
        self.indices = cols.astype(np.int32)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=nf))]).astype(np.int32)
        self.data = Am[:, rows, cols]  # [N, nnz]

    def at(self, i: int, k: int, w: float):
        """Sample i's matrix, or w of the way to sample k's."""
        d = self.data[i] if w == 0 else (1 - w) * self.data[i] + w * self.data[k]
        return scipy.sparse.csr_matrix((d, self.indices, self.indptr), shape=self.shape)


def monodromy(tangent: np.ndarray, omega: float, mass: float, damping: float, substeps: int = 1) -> np.ndarray:
    """The monodromy matrix ``[2nf, 2nf]`` of m y'' + B y' + K(t) y = 0 over T = 2 pi / omega,
    acting on (y, y') stacked ``[y_0..y_nf-1, y'_0..y'_nf-1]``.

    ``tangent`` ``[N, nf, nf]``: K at t_s = s T / N (s = 0..N-1, periodic; symmetric; finite); K
    is taken linear between samples, and each sample interval is at least ``substeps``
    velocity-Verlet steps of the undamped u = exp(g t) y (g = B / 2m), more where the stiffest
    mode needs them (``STEP_OMEGA``), exp(-g T) applied at the end. omega, mass > 0."""
    Mu, gT = _undamped(tangent, omega, mass, damping, substeps)
    return math.exp(-gT) * Mu


def multipliers(tangent: np.ndarray, omega: float, mass: float, damping: float, substeps: int = 1) -> np.ndarray:
    """The Floquet multipliers ``[2nf]`` (complex, by decreasing modulus) of the variational
    equation (:func:`monodromy`, same arguments)."""
    mu = np.linalg.eigvals(monodromy(tangent, omega, mass, damping, substeps))
    return mu[np.argsort(-np.abs(mu))]


def leading_mode(tangent: np.ndarray, omega: float, mass: float, damping: float) -> tuple[complex, np.ndarray]:
    """(the multiplier of largest modulus, its eigenvector ``[2nf]``, (y, y') at t = 0, real
    where the multiplier is): :func:`monodromy`'s eigendecomposition (5 ms at nf = 54: only for
    an orbit found unstable)."""
    mu, vec = np.linalg.eig(monodromy(tangent, omega, mass, damping))
    i = int(np.argmax(np.abs(mu)))
    v = vec[:, i]
    if is_real(mu[i]):
        v = v.real if np.abs(v.real).max() >= np.abs(v.imag).max() else v.imag
    return complex(mu[i]), v


def is_real(mu: complex) -> bool:
    """Whether a multiplier is real to the eigensolver's round-off (``REAL_TOL`` of its modulus)."""
    return abs(mu.imag) <= REAL_TOL * abs(mu)


def spectral_radius_bound(M: np.ndarray, squarings: int = SQUARINGS) -> float:
    """An upper bound on max |eigenvalue| of ``M`` ``[n, n]``: ||M^k||_F^(1/k), k = 2^squarings
    (never below the spectral radius; above it by at most (sqrt(n) kappa)^(1/k), kappa the
    condition of M's eigenvectors). A third of the cost of the eigenvalues of a 108 x 108
    monodromy, and on the side that never calls an unstable orbit stable."""
    A = np.asarray(M, float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"M must be square, got shape {A.shape}")
    log = 0.0
    for j in range(squarings):
        nrm = float(np.linalg.norm(A))
        if nrm == 0.0:
            return 0.0
        A = A / nrm
        log = 2 * (log + math.log(nrm))  # log ||M^(2^j)|| after this squaring, carried along
        A = A @ A
    nrm = float(np.linalg.norm(A))
    if nrm == 0.0:
        return 0.0
    return math.exp((log + math.log(nrm)) / 2 ** squarings)


def largest_multiplier(tangent: np.ndarray, omega: float, mass: float, damping: float, substeps: int = 1,
                       squarings: int = SQUARINGS) -> float:
    """max |multiplier| of the variational equation (:func:`monodromy`, same arguments), from
    above (:func:`spectral_radius_bound`): above 1 the orbit is unstable."""
    Mu, gT = _undamped(tangent, omega, mass, damping, substeps)
    r = spectral_radius_bound(Mu, squarings)  # exp(-g T) applied after: it underflows at large g T
    return math.exp(math.log(r) - gT) if 0 < r < math.inf else (0.0 if r == 0 else math.inf)
