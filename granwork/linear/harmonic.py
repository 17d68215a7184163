"""Harmonic balance: the nonlinear periodic steady state of the driven packing.

The drive is periodic (one frequency omega), so the damped packing's steady state is a periodic
orbit. Its unknowns are the Fourier coefficients, harmonics 0..H of omega, of every free DOF's
displacement from the relaxed packing:

    x_f(t) = c_0 + sum_h (a_h cos(h omega t) + b_h sin(h omega t)),

stored as ``X [2H+1, nf]`` (row 0 the constant, row 2h-1 the cosine, row 2h the sine of
harmonic h; nf free DOFs in ascending DOF order). The driven ports' x is prescribed,
``a_p sin(omega t + phi_p)``, their y held. The residual of each harmonic is

    D(h omega) X_h - F_h(X),

D the dynamic operator of one harmonic (continuous: -m nu^2 + i nu B; or the discretised
velocity-Verlet recurrence's ``c(nu)`` of ``granwork.linear.discrete``, whose periodic orbit,
sampled at the MD steps, solves the recurrence exactly up to the truncation), and F_h the
Galerkin projection of the contact and wall forces evaluated at N samples per period
(alternating frequency-time). The Jacobian is exact: the time-domain tangent stiffness (the
packing's own Hessian, ``granwork.linear.packing`` / ``granwork.linear.batch``) at each sample,
projected on the basis. Newton from zero displacement (its first step is the linear response),
with a backtracking line search on the residual norm, which the contact law's kink at touching
needs.

DOF order as everywhere: ``x0, y0, x1, y1, ...``. Pure numpy/scipy; no LAMMPS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from granwork.linear import batch, packing as linear

# inexact Newton: each step's linear solve to this fraction of the residual (the quadratic
# convergence then still reaches tol in one more step at most; measured: same gains to 1e-12)
GMRES_RTOL = 1e-6
HARMONICS = 8  # default H: measured enough for 1e-4 on the opening materials (README, Accuracy)


@dataclass
class Orbit:
    """A periodic orbit found by :func:`solve`."""
    coefficients: np.ndarray  # X [2H+1, nf], displacement coefficients of the free DOFs
    free: np.ndarray  # [nf] free DOF indices
    port_coefficients: np.ndarray  # [2H+1, 3] x coefficients of (source, input1, input2)
    omega: float
    converged: bool
    residual: float  # final max |residual| / max |D X| (scale-free)
    iterations: int

    def harmonic(self, h: int) -> np.ndarray:
        """Complex amplitude ``[nf]`` of harmonic h with x = Im(z e^{i h omega t}) (the linear
        engine's convention): z = b_h + i a_h."""
        X = self.coefficients
        if h == 0:
            return X[0].astype(complex)
        return X[2 * h] + 1j * X[2 * h - 1]

    def displacement(self, t, n: int) -> np.ndarray:
        """Displacement ``[len(t), 2n]`` of every DOF at times t (ports included, y held)."""
        t = np.atleast_1d(np.asarray(t, float))
        E = basis(t, self.omega, (self.coefficients.shape[0] - 1) // 2)
        out = np.zeros((len(t), 2 * n))
        out[:, self.free] = E @ self.coefficients
        return out


def basis(t: np.ndarray, omega: float, H: int) -> np.ndarray:
    """``[len(t), 2H+1]``: 1, cos(w t), sin(w t), cos(2 w t), ... at times t."""
    t = np.asarray(t, float)
    E = np.empty((len(t), 2 * H + 1))
    E[:, 0] = 1.0
    for h in range(1, H + 1):
        E[:, 2 * h - 1] = np.cos(h * omega * t)
        E[:, 2 * h] = np.sin(h * omega * t)
    return E


def dynamic_operator(c: np.ndarray) -> np.ndarray:
    """``[2H+1, 2H+1]`` block-diagonal operator acting on the coefficient rows, from the complex
    scalar c(h omega) ``[H+1]`` of each harmonic (c[0] the constant's, real): on x = Re(z e^{i nu
    t}), z = a - i b, the operator multiplies z by c."""
    H = len(c) - 1
    D = np.zeros((2 * H + 1, 2 * H + 1))
    D[0, 0] = c[0].real
    for h in range(1, H + 1):
        re, im = c[h].real, c[h].imag
        a, b = 2 * h - 1, 2 * h
        D[a, a], D[a, b] = re, im
        D[b, a], D[b, b] = -im, re
    return D


def continuous_c(omega: float, H: int, mass: float, damping: float) -> np.ndarray:
    """c(h omega) = -m (h omega)^2 + i h omega B, ``[H+1]``."""
    nu = omega * np.arange(H + 1)
    return -mass * nu * nu + 1j * nu * damping


def discrete_c(omega: float, H: int, mass: float, damping: float, dt: float) -> np.ndarray:
    """The velocity-Verlet recurrence's c(h omega) ``[H+1]`` (``granwork.linear.discrete``): m' the
    integrated mass, B the fix viscous damping."""
    th = omega * dt * np.arange(H + 1)
    return mass * (2 * np.cos(th) - 2) / dt ** 2 + damping * (1 - np.exp(-1j * th)) / dt


class _Forces:
    """Forces ``[N, 2n]`` and Hessians ``[N, 2n, 2n]`` of one material at N configurations: the
    batched small-packing kernel (``granwork.linear.batch``) for harmonic contacts, else the
    general ``granwork.linear.packing`` one configuration at a time."""

    def __init__(self, k, diameter, lx, ly, mixing, contact):
        self.args = (np.asarray(k, float), diameter, lx, ly, mixing, contact)
        self.n = len(self.args[0])
        self._stacks: dict = {}  # by batch size: a stack keeps its pair selection (dense.DRIFT)
        self._batched = (contact == "harmonic" and self.n <= linear._ALL_PAIRS_MAX_N and ly >= diameter)

    def at(self, q: np.ndarray):
        k, diameter, lx, ly, mixing, contact = self.args
        N = len(q)
        if self._batched:
            if N not in self._stacks:
                self._stacks[N] = batch._Stack(np.tile(k, (N, 1)), diameter, lx, ly, mixing)
            _, g, hess, _ = self._stacks[N].at(np.arange(N), q, lift=False)
            return -g, hess
        f = np.empty((N, 2 * self.n))
        hs = np.empty((N, 2 * self.n, 2 * self.n))
        for s in range(N):
            pos = q[s].reshape(self.n, 2)
            terms = linear.contact_terms(pos, *self.args)
            f[s] = linear.energy_and_forces(pos, *self.args, terms=terms)[1].ravel()
            hs[s] = linear.hessian(pos, *self.args, terms=terms)
        return f, hs


def port_coefficients(amplitudes, phases, H: int) -> np.ndarray:
    """x coefficients ``[2H+1, p]`` of ports driven a_p sin(omega t + phi_p)."""
    P = np.zeros((2 * H + 1, len(amplitudes)))
    P[1] = np.asarray(amplitudes) * np.sin(phases)
    P[2] = np.asarray(amplitudes) * np.cos(phases)
    return P


def solve(pos, k, diameter, lx, ly, ports, port_amplitudes, port_phases, omega, c, mixing="published",
          contact="harmonic", samples: int | None = None, tol: float = 1e-10, maxiter: int = 30) -> Orbit:
    """The periodic orbit of the packing driven at its ports: :func:`solve_cases` of one drive,
    ``port_amplitudes`` ``[3]``."""
    return solve_cases(pos, k, diameter, lx, ly, ports, np.asarray(port_amplitudes, float)[None], port_phases,
                       omega, c, mixing, contact, samples, tol, maxiter)[0]


def solve_cases(pos, k, diameter, lx, ly, ports, port_amplitudes, port_phases, omega, c, mixing="published",
                contact="harmonic", samples: int | None = None, tol: float = 1e-10, maxiter: int = 30,
                continuation: int = 4, starts=None) -> list[Orbit]:
    """The periodic orbits of the packing driven at its ports, one per row of ``port_amplitudes``.

    Args:
        pos: relaxed positions ``[n, 2]``; k ``[n]``; diameter, lx, ly floats.
        ports: driven particle indices ``[3]`` (source, input1, input2); an input of amplitude 0
            is held (its x and y fixed), as in the MD.
        port_amplitudes ``[c, 3]`` (one row per drive case), port_phases ``[3]``; port x =
            x_relaxed + a sin(omega t + phi).
        c: complex ``[H+1]``, the dynamic operator of each harmonic (:func:`continuous_c`,
            :func:`discrete_c`); H = len(c) - 1.
        samples: N time samples per period (default 8H, at least 32: the kink of the contact
            force at touching makes the force's spectrum decay slowly, and aliasing must stay
            below the tolerance).
        tol: convergence on max |residual| relative to max |D X| (the inertial-damping force),
            or to the round-off floor of the contact forces where that is larger.
        starts: X ``[2H+1, nf]`` per case to start Newton from (None: zero displacement, whose
            first step is the linear response), e.g. the orbit of a nearby operator.
        continuation: a case whose Newton from its start fails is solved again along the drive
            amplitude, in this many equal steps, each starting from the last orbit scaled (the
            kink at touching can trap Newton far from the orbit of a strongly opening drive).
    Returns one :class:`Orbit` per case (``converged`` False when Newton did not get below
    ``tol`` in ``maxiter`` steps, continuation included). The cases are independent Newton
    iterations whose force evaluations share calls (one stack of all their samples).
    """
    amps = np.atleast_2d(np.asarray(port_amplitudes, float))
    args = (pos, k, diameter, lx, ly, ports)
    rest = (omega, c, mixing, contact, samples, tol, maxiter)
    out = _newton_cases(*args, amps, port_phases, *rest, starts=starts)
    for ci, o in enumerate(out):
        if o.converged or continuation < 2:
            continue
        X, its = None, 0
        for f in np.arange(1, continuation + 1) / continuation:
            start = None if X is None else X * (f / (f - 1 / continuation))
            o = _newton_cases(*args, f * amps[ci][None], port_phases, *rest, starts=[start])[0]
            its += o.iterations
            if not o.converged:
                break
            X = o.coefficients
        o.iterations = its
        out[ci] = o
    return out


def _newton_cases(pos, k, diameter, lx, ly, ports, port_amplitudes, port_phases, omega, c, mixing, contact,
                  samples, tol, maxiter, starts=None) -> list[Orbit]:
    """:func:`solve_cases`'s Newton iterations from ``starts`` (X per case, None: zero)."""
    H = len(c) - 1
    n = len(k)
    N = samples or max(32, 8 * H)
    if N < 4 * H + 1:
        raise ValueError(f"samples must be at least 4H+1 = {4 * H + 1}, got {N}")
    ports = np.asarray(ports, int)
    amps = np.atleast_2d(np.asarray(port_amplitudes, float))
    nc = len(amps)
    free = np.setdiff1d(np.arange(2 * n), np.concatenate([2 * ports, 2 * ports + 1]))
    nf, A = len(free), 2 * H + 1
    t = 2 * math.pi * np.arange(N) / (N * omega)
    E = basis(t, omega, H)  # [N, A]
    w = np.full(A, 2.0 / N)
    w[0] = 1.0 / N
    Ew = (E * w).T  # [A, N]: the Galerkin projection
    P = [port_coefficients(a, port_phases, H) for a in amps]  # [A, 3] each
    q_ports = np.array([E @ p for p in P])  # [c, N, 3]
    q0 = np.asarray(pos, float).ravel()
    D = dynamic_operator(np.asarray(c, complex))
    forces = _Forces(k, diameter, lx, ly, mixing, contact)

    def evaluate(cases, Xs):
        """Residuals [A, nf], D X and free-free tangent stiffnesses [N, nf, nf] of each case."""
        b = len(cases)
        Xs = np.array(Xs)  # [b, A, nf]
        Q = np.tile(q0, (b * N, 1)).reshape(b, N, 2 * n)
        Q[:, :, free] += np.matmul(E, Xs)
        Q[:, :, 2 * ports] += q_ports[list(cases)]
        f, hs = forces.at(Q.reshape(-1, 2 * n))
        f = f.reshape(b, N, 2 * n)[:, :, free]
        kff = hs[:, free[:, None], free[None, :]].reshape(b, N, nf, nf)
        DX = np.matmul(D, Xs)
        R = DX - np.matmul(Ew, f)
        return [(R[r], DX[r], kff[r]) for r in range(b)]

    # round-off floor of the residual: the contact forces themselves are O(k strain / D) at every
    # sample, and summing them leaves ~1e-16 of that (reached at tiny amplitudes)
    floor = 1e-13 * float(np.max(k)) / diameter

    def size(R, DX):
        return float(np.abs(R).max() / max(np.abs(DX).max(), floor / tol, 1e-300))

    # preconditioner: the exact inverse of the Jacobian at rest (K constant over the period),
    # harmonic by harmonic in complex form (z = a - i b): (K_ff + c_h) dz = r_z
    k0 = forces.at(q0[None])[1][0][np.ix_(free, free)]
    inv = np.linalg.inv(k0[None] + np.asarray(c, complex)[:, None, None] * np.eye(nf)[None])  # [H+1, nf, nf]

    def precondition(r, b):
        r = r.reshape(b, A, nf)
        z = np.empty((b, H + 1, nf), complex)
        z[:, 0] = r[:, 0]
        z[:, 1:] = r[:, 1::2] - 1j * r[:, 2::2]
        d = np.matmul(inv[None], z[..., None])[..., 0]
        out = np.empty((b, A, nf))
        out[:, 0] = d[:, 0].real
        out[:, 1::2] = d[:, 1:].real
        out[:, 2::2] = -d[:, 1:].imag
        return out.ravel()

    def newton_steps(states):
        """The Newton steps ``[A, nf]`` of several cases from their (R, kff): one GMRES on the
        block-diagonal system of all of them (one call's overhead instead of one per case), each
        right-hand side scaled to unit norm so that each case is solved to GMRES_RTOL of its own."""
        b = len(states)
        kffs = np.concatenate([kff for _, kff in states])  # [b N, nf, nf]
        # the tangent stiffness of every sample as one block-diagonal sparse matrix: a packing's
        # Hessian has ~14 nonzeros a row, and a sparse product beats b N small dense ones
        pi, pj = np.nonzero(np.any(kffs != 0, axis=0))  # the union of the samples' patterns
        base = (nf * np.arange(b * N))[:, None]
        kbd = scipy.sparse.csr_matrix((kffs[:, pi, pj].ravel(), ((base + pi).ravel(), (base + pj).ravel())),
                                      shape=(b * N * nf, b * N * nf))

        def jv(v):
            v = v.reshape(b, A, nf)
            return (np.matmul(D, v) + np.matmul(Ew, (kbd @ np.matmul(E, v).ravel()).reshape(b, N, nf))).ravel()
        size_ = b * A * nf
        J = scipy.sparse.linalg.LinearOperator((size_, size_), matvec=jv)
        pre = scipy.sparse.linalg.LinearOperator((size_, size_), matvec=lambda r: precondition(r, b))
        scale = np.array([max(np.linalg.norm(R), 1e-300) for R, _ in states])
        rhs = -np.concatenate([R.ravel() / sc for (R, _), sc in zip(states, scale)])
        step, _ = scipy.sparse.linalg.gmres(J, rhs, M=pre, rtol=GMRES_RTOL, atol=0.0, restart=60, maxiter=20)
        return [st * sc for st, sc in zip(step.reshape(b, A, nf), scale)]

    X = [np.zeros((A, nf)) if starts is None or starts[ci] is None else np.array(starts[ci], float)
         for ci in range(nc)]
    state = evaluate(range(nc), X)  # (R, DX, kff) per case
    err = [np.inf] * nc
    its = [0] * nc
    done = [False] * nc
    active = list(range(nc))
    for _ in range(maxiter):
        if not active:
            break
        steps = dict(zip(active, newton_steps([(state[ci][0], state[ci][2]) for ci in active])))
        norms = {ci: np.linalg.norm(state[ci][0]) for ci in active}
        alpha = {ci: 1.0 for ci in active}
        trial = list(active)
        # backtracking on the residual norm, the cases still searching evaluated together
        while trial:
            res = evaluate(trial, [X[ci] + alpha[ci] * steps[ci] for ci in trial])
            again = []
            for ci, st in zip(trial, res):
                if np.linalg.norm(st[0]) < norms[ci] or alpha[ci] < 1e-3:
                    X[ci] = X[ci] + alpha[ci] * steps[ci]
                    state[ci] = st
                else:
                    alpha[ci] *= 0.5
                    again.append(ci)
            trial = again
        still = []
        for ci in active:
            its[ci] += 1
            err[ci] = size(state[ci][0], state[ci][1])
            if err[ci] < tol and np.all(np.isfinite(X[ci])):
                done[ci] = True
            else:
                still.append(ci)
        active = still
    return [Orbit(X[ci], free, P[ci], float(omega), done[ci], err[ci], its[ci]) for ci in range(nc)]


def orbit_gains(orbits, output: int, free: np.ndarray, amplitude: float, cases) -> np.ndarray:
    """Gains ``[len(orbits)]``: |fundamental of the output's x| over the ports' drive amplitudes
    (the published denominator, as ``granwork.measure.gains``), one orbit per case."""
    col = int(np.flatnonzero(free == 2 * output)[0])
    out = []
    for o, case in zip(orbits, cases):
        denom = amplitude * (1 + int(case[0]) + int(case[1]))
        out.append(abs(o.harmonic(1)[col]) / denom)
    return np.array(out)
