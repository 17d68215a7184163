"""Floquet stability of a periodic orbit: the monodromy matrix of the variational equation
about it over one period, and its multipliers.

About an orbit x*(t) of m x'' + B x' = F(x) (period T = 2 pi / omega) a small departure y obeys

    m y'' + B y' + K(t) y = 0,    K(t) the tangent stiffness -dF/dx along the orbit,

and after one period (y, y') -> M (y, y'), M the monodromy matrix ``[2nf, 2nf]``. The orbit is
stable where every multiplier (eigenvalue of M) is inside the unit circle. With y = exp(-g t) u,
g = B / 2m, the damping drops out: u'' + (K(t)/m - g^2) u = 0 is Hamiltonian (K symmetric), its
multipliers come in pairs (lambda, 1/lambda), and those of the damped equation are exp(-g T)
lambda. A symplectic scheme keeps that structure exactly, so a stable (elliptic) multiplier
has |lambda| = 1 to round-off whatever the step, and every multiplier of a stable orbit is
exp(-g T) in modulus; only a parametric resonance (|lambda| > 1) moves the largest one up. Here:
velocity Verlet (Stormer) on u, the tangent at the samples, linear between them.

Pure numpy; no packing, no orbit object.
"""
from __future__ import annotations

import math

import numpy as np

# the largest |multiplier| from the orbit's own tangent samples (64 a period at 8 harmonics)
# against 512: at most 0.024 off (3.0% of it) on the 186 orbit starts of the accuracy study's
# materials at omega 10 and 20, 0.050 on 766 of a random population (one orbit, 0.792 against
# 0.742; the others within 0.016; README, Accuracy); an orbit is called unstable above 1 + this
MULTIPLIER_ERROR = 0.05
SQUARINGS = 10  # spectral_radius_bound's k = 1024: sqrt(108) kappa = 1e3 overstates it by 0.7%


def monodromy(tangent: np.ndarray, omega: float, mass: float, damping: float, substeps: int = 1) -> np.ndarray:
    """The monodromy matrix ``[2nf, 2nf]`` of m y'' + B y' + K(t) y = 0 over T = 2 pi / omega,
    acting on (y, y') stacked ``[y_0..y_nf-1, y'_0..y'_nf-1]``.

    ``tangent`` ``[N, nf, nf]``: K at t_s = s T / N (s = 0..N-1, periodic; symmetric); K is
    taken linear between samples, and each sample interval is ``substeps`` velocity-Verlet
    steps of the undamped u = exp(g t) y (g = B / 2m), exp(-g T) applied at the end."""
    K = np.asarray(tangent, float)
    if K.ndim != 3 or K.shape[1] != K.shape[2]:
        raise ValueError(f"tangent must be [N, nf, nf], got shape {K.shape}")
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    N, nf, _ = K.shape
    T = 2 * math.pi / omega
    g = damping / (2 * mass)
    h = T / (N * substeps)
    Am = K / mass  # u'' = -(K(t)/m - g^2) u, the g^2 on the diagonal
    idx = np.arange(nf)
    Am[:, idx, idx] -= g * g
    # (u, u') at t = 0 from (y, y'): u = y, u' = y' + g y; every column one initial condition
    U = np.zeros((nf, 2 * nf))
    V = np.zeros((nf, 2 * nf))
    U[idx, idx] = 1.0
    V[idx, idx] = g
    V[idx, nf + idx] = 1.0
    # velocity Verlet, the half kicks of consecutive steps merged (leapfrog)
    a = Am[0] @ U
    V -= 0.5 * h * a
    steps = N * substeps
    for k in range(1, steps + 1):
        U += h * V
        s, j = divmod(k, substeps)
        A = Am[s % N] if j == 0 else (1 - j / substeps) * Am[s % N] + (j / substeps) * Am[(s + 1) % N]
        np.matmul(A, U, out=a)
        V -= (0.5 if k == steps else 1.0) * h * a
    decay = math.exp(-g * T)
    # back to (y, y') at T: y = exp(-g T) u, y' = exp(-g T) (u' - g u)
    return decay * np.vstack([U, V - g * U])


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
    if abs(mu[i].imag) <= 1e-12 * abs(mu[i]):
        v = v.real if np.abs(v.real).max() >= np.abs(v.imag).max() else v.imag
    return complex(mu[i]), v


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
    return spectral_radius_bound(monodromy(tangent, omega, mass, damping, substeps), squarings)
