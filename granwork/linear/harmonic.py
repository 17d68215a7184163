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
projected on the basis. Newton from the linear response at rest (what its first step from zero
displacement would give) or from a nearby orbit (:func:`solve_cases`' starts, :func:`step_cases`),
with a backtracking line search on the residual norm, which the contact law's kink at touching
needs.

DOF order as everywhere: ``x0, y0, x1, y1, ...``. Pure numpy/scipy; no LAMMPS.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from granwork.linear import batch, dense, packing as linear

# inexact Newton: each step's linear solve to this fraction of the residual (the quadratic
# convergence then still reaches tol in one more step at most; measured: same gains to 1e-12)
GMRES_RTOL = 1e-6
# restarts of one GMRES solve: on the accuracy study's 41 materials a solve took at most 33
# products; where the at-rest preconditioner is far off (a drive that opens every contact, a
# Newton start far from any orbit) a solve took up to 1,200 (20 cycles) and the Newton failed
# anyway (one material at amplitude 1e-2: 38,600 products, 7 s, for no orbit). The step of an
# unfinished solve is still a descent direction for the line search.
GMRES_CYCLES = 2
# the one Newton step of step_cases, solved to this fraction of its residual: its result enters
# only through the correction (~1e-3 of the gain), of which 1e-4 is ~1e-7 of the gain
STEP_RTOL = 1e-4
HARMONICS = 8  # default H: measured enough for 1e-4 on the opening materials (docs/history/accuracy.md)
# Newton steps per attempt: on the accuracy study's 41 materials (omega 10 and 20, H = 8) the 209
# attempts that converged took at most 13 steps (all but one at most 7); one still off after
# MAXITER is past a fold or trapped at the kink, where more steps were wasted (30 before)
MAXITER = 15
# an attempt whose residual fell by less than STALL_FALL over its last STALL_STEPS steps is given
# up as stalled (past a fold, or trapped at the kink) before MAXITER: on the accuracy study's 41
# materials and 130 random ones (omega 10 and 20, 521 attempts that converged) no converging
# attempt's residual fell by less than 0.6 over any three steps (the slowest: held4 #3 at omega
# 20, 13 steps through the kink, 0.595; the random ones' at most 0.001), while the 13 that
# failed (held2's folds) each ran all 15 steps, their residual flat from the second or the fifth
# on; with the rule they stop after 4-8 (docs/studies/harmonic_balance/newton_stall.py)
STALL_STEPS = 3
STALL_FALL = 0.9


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
    # for a start on a nearby operator (:func:`solve_cases`' ``starts``): the Galerkin forces
    # F(X) [2H+1, nf] at the coefficients and the free-free tangent stiffness at the samples
    # [N, nf, nf], of the coefficients or, where Newton's last step was evaluated for its forces
    # alone, of the iterate before it (None once dropped: ``orbit`` keeps it only until the
    # partner orbit is solved)
    forces: np.ndarray | None = field(default=None, repr=False)
    tangent: np.ndarray | None = field(default=None, repr=False)
    # found by a rescue after Newton from its start failed (past a fold of the response, or where
    # most contacts open): pseudo-transient continuation from rest or a scaled restart
    # (JUMP_SCALES). Where several orbits coexist a scaled restart's may not be the one the
    # packing reaches from rest
    restarted: bool = False
    # max |Floquet multiplier| of the orbit from above (``granwork.linear.floquet``), None where
    # not checked (``orbit.items_orbits``' ``stability``)
    multiplier: float | None = None
    # the orbit's period in drive periods: 2 for one found past a period doubling
    # (:func:`period_doubled`), whose omega is then half the drive's and whose harmonic 2 is the
    # drive's frequency
    period: int = 1

    @property
    def harmonics(self) -> int:
        """H: the orbit's coefficients are ``[2H+1, nf]``."""
        return (self.coefficients.shape[0] - 1) // 2

    def harmonic(self, h: int) -> np.ndarray:
        """Complex amplitude ``[nf]`` of harmonic h with x = Im(z e^{i h omega t}) (the linear
        engine's convention): z = b_h + i a_h."""
        X = self.coefficients
        if h == 0:
            return X[0].astype(complex)
        return X[2 * h] + 1j * X[2 * h - 1]

    def at_drive(self) -> np.ndarray:
        """:meth:`harmonic` ``[nf]`` at the drive frequency (harmonic ``period``)."""
        return self.harmonic(self.period)

    def displacement(self, t, n: int) -> np.ndarray:
        """Displacement ``[len(t), 2n]`` of every DOF at times t (ports included, y held)."""
        t = np.atleast_1d(np.asarray(t, float))
        E = basis(t, self.omega, self.harmonics)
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

    def __init__(self, k, diameter, lx, ly, mixing, contact, anchor: np.ndarray):
        self.args = (np.asarray(k, float), diameter, lx, ly, mixing, contact)
        self.n = len(self.args[0])
        self._batched = (contact == "harmonic" and self.n <= linear._ALL_PAIRS_MAX_N and ly >= diameter)
        # ``anchor`` [2n]: the relaxed packing, the reference of the pair selection. Every sample of
        # every call is a row of one one-material stack (rows all 0) whose pairs are selected once
        # about the anchor: per-row references made the selection again for each batch size and
        # each row that had held another case's sample (5% of an opening material's CPU), and for
        # every call of a Newton iterate far from any orbit (13-18 ms a 4-case call against 4).
        # An orbit's samples stay within dense.DRIFT of the anchor; a call whose samples moved
        # further takes the stack of drift DRIFT * 2^j, with the pairs that can touch within it.
        # Which superset of the contacts is evaluated changes no bit.
        self.anchor = np.asarray(anchor, float).ravel()
        self._stacks: dict = {}  # by drift level j

    def at(self, q: np.ndarray, keep: np.ndarray | None = None, hessian: bool = True):
        """(forces [N, 2n], Hessians [N, 2n, 2n], or with ``keep`` only those DOFs' rows and
        columns [N, k, k], or None without ``hessian``: the forces alone, a tenth of the cost) at q
        ``[N, 2n]``."""
        k, diameter, lx, ly, mixing, contact = self.args
        N = len(q)
        if self._batched:
            moved = float(np.abs(q - self.anchor).max()) / (dense.DRIFT * diameter)
            # moved < 2^j (a non-finite sample: level 0, its NaN forces end the iterate as before)
            j = math.floor(math.log2(moved)) + 1 if 1.0 <= moved < math.inf else 0
            if j not in self._stacks:
                self._stacks[j] = batch._Stack(k[None], diameter, lx, ly, mixing, reference=self.anchor[None],
                                               drift=dense.DRIFT * 2.0 ** j)
            _, g, hess, _ = self._stacks[j].at(np.zeros(N, int), q, lift=False, keep=keep, hessian=hessian)
            return -g, hess
        f = np.empty((N, 2 * self.n))
        hs = np.empty((N, 2 * self.n, 2 * self.n))
        for s in range(N):
            pos = q[s].reshape(self.n, 2)
            terms = linear.contact_terms(pos, *self.args)
            f[s] = linear.energy_and_forces(pos, *self.args, terms=terms)[1].ravel()
            if hessian:
                hs[s] = linear.hessian(pos, *self.args, terms=terms)
        if not hessian:
            return f, None
        return (f, hs) if keep is None else (f, hs[:, keep[:, None], keep[None, :]])


def port_coefficients(amplitudes, phases, H: int) -> np.ndarray:
    """x coefficients ``[2H+1, p]`` of ports driven a_p sin(omega t + phi_p)."""
    P = np.zeros((2 * H + 1, len(amplitudes)))
    P[1] = np.asarray(amplitudes) * np.sin(phases)
    P[2] = np.asarray(amplitudes) * np.cos(phases)
    return P


def solve(pos, k, diameter, lx, ly, ports, port_amplitudes, port_phases, omega, c, mixing="published",
          contact="harmonic", samples: int | None = None, tol: float = 1e-10, maxiter: int = MAXITER) -> Orbit:
    """The periodic orbit of the packing driven at its ports: :func:`solve_cases` of one drive,
    ``port_amplitudes`` ``[3]``."""
    return solve_cases(pos, k, diameter, lx, ly, ports, np.asarray(port_amplitudes, float)[None], port_phases,
                       omega, c, mixing, contact, samples, tol, maxiter)[0]


def solve_cases(pos, k, diameter, lx, ly, ports, port_amplitudes, port_phases, omega, c, mixing="published",
                contact="harmonic", samples: int | None = None, tol: float = 1e-10, maxiter: int = MAXITER,
                continuation: int = 4, starts=None) -> list[Orbit]:
    """The periodic orbits of the packing driven at its ports, one per row of ``port_amplitudes``.

    Args:
        pos: relaxed positions ``[n, 2]``; k ``[n]``; diameter, lx, ly floats.
        ports: driven particle indices ``[3]`` (source, input1, input2); an input of amplitude 0
            is held (its x and y fixed), as in the MD.
        port_amplitudes ``[c, 3]`` (one row per drive case), port_phases ``[3]``; port x =
            x_relaxed + a sin(omega t + phi).
        omega: the drive frequency, one float or one per case ``[c]``.
        c: complex ``[H+1]`` (or ``[c, H+1]``, one per case), the dynamic operator of each harmonic
            (:func:`continuous_c`, :func:`discrete_c`); H = len(c) - 1.
        samples: N time samples per period (default 8H, at least 32: the kink of the contact
            force at touching makes the force's spectrum decay slowly, and aliasing must stay
            below the tolerance).
        tol: convergence on max |residual| relative to max |D X| (the inertial-damping force),
            or to the round-off floor of the contact forces where that is larger.
        starts: per case where Newton starts: None (the linear response at rest, which a first
            step from zero displacement would give), X ``[2H+1, nf]``, or an :class:`Orbit` of
            the same drive (e.g. of a nearby operator), whose stored forces and tangent then save
            the first evaluation.
        continuation: a case whose Newton from its start fails is first solved by
            pseudo-transient continuation from rest (:func:`_pseudo_transient`: the drive's
            slow flow followed to its orbit, at most PTC_STEPS steps whatever ``maxiter``; the
            orbit is ``restarted``). Where that fails too, it is solved again along the drive
            amplitude, in this many equal steps, each starting from the last orbit scaled (the
            kink at touching can trap Newton far from the orbit of a strongly opening drive),
            and where that stalls part way up (a fold), Newton at the full drive from the
            linear start scaled by each of ``JUMP_SCALES`` (:func:`_jump`; ``restarted``).
            Below 2: no rescue at all. Each case is rescued on its own: its orbit does not
            depend on the other cases of the call.
    Returns one :class:`Orbit` per case (``converged`` False when Newton did not get below
    ``tol`` in ``maxiter`` steps or stalled before (``STALL_STEPS``), continuation and restarts
    included), each with its forces and tangent. The
    cases are independent Newton iterations whose force evaluations share calls (one stack of
    all their samples) and whose linear solves share one call of :func:`gmres_cases`.
    """
    amps = np.atleast_2d(np.asarray(port_amplitudes, float))
    omegas, cs = _per_case(omega, c, len(amps))
    sys_ = _System(pos, k, diameter, lx, ly, ports, port_phases, cs.shape[1] - 1, mixing, contact, samples)
    out = sys_.newton(amps, omegas, cs, tol, maxiter, starts)
    if continuation < 2:
        return out
    failed = [ci for ci, o in enumerate(out) if not o.converged]
    for ci, o in zip(failed, _pseudo_transient(sys_, amps, omegas, cs, tol, failed)):
        its = out[ci].iterations + o.iterations
        if o.converged:
            o.iterations = its
            out[ci] = o
        else:
            out[ci] = _rescue(sys_, amps, omegas, cs, tol, maxiter, ci, continuation, its)
    return out


# Pseudo-transient continuation (Kelley and Keyes, SIAM J. Numer. Anal. 35, 1998) of a case whose
# Newton failed: from rest, steps (J + G / tau) dX = -R(X), G_h = B + 2 i m h omega the slow-flow
# operator of harmonic h (x = Re(z e^{i h omega t}) with z varying slowly: m x'' + B x' gives
# G z' + c_h z), so the first steps follow the drive's envelope from rest as the packing would,
# and tau grows as the residual falls (switched evolution relaxation) until the steps are
# Newton's. On the 17 cases of the accuracy study whose first Newton failed (held2 #0, #2, #3 and
# 10 of fold9012's 11 materials; the restarts had found 2 of them), PTC_TAU 0.3 converged on all 17
# in 9-16 steps (18-61 ms), to the truth's orbit (within its 8-harmonic truncation, 2e-3) but on
# fold9012 #8's case 11, an unstable orbit (orbit.CONFIRMED_ERROR); 1 and 3 failed on 9 of the 13
# fold9012 cases each (docs/studies/harmonic_balance/README.md, 2026-12-22, branch ptc).
PTC_TAU = 0.3
PTC_TAU_MAX = 1e12
# the converging runs took at most 16 steps from rest; those that failed (the published seed-1
# best at amplitude 1e-2 and 3e-2, where most contacts open) wandered at 0.1-1 of their first
# residual for 40 steps, where the rescues after this one found 2 of the 3 (amplitude 1e-2)
PTC_STEPS = 24
PTC_RTOL = 1e-3  # each step's linear solve: the step is a pseudo-time step, exact only at the end


def _slow_flow(cs: np.ndarray, omegas: np.ndarray) -> np.ndarray:
    """``[b, H+1]``: G_h = B + 2 i m h omega of each case, m and B read off its operator's first
    harmonic, c_1 = -m omega^2 + i omega B (exact for the continuous operator; the discrete one
    differs by its time-step error, which changes the pseudo-time path, not the orbit)."""
    c1 = cs[:, 1]
    mass, damping = -c1.real / omegas ** 2, c1.imag / omegas
    h = np.arange(cs.shape[1])
    return damping[:, None] + 2j * (mass * omegas)[:, None] * h[None, :]


def _pseudo_transient(sys_, amps, omegas, cs, tol, cases) -> list["Orbit"]:
    """One :class:`Orbit` per case of ``cases`` (indices into ``amps`` ``[c, 3]``, ``omegas``,
    ``cs``): pseudo-transient continuation from rest (the comment above PTC_TAU), at most
    PTC_STEPS steps, the cases solved together; ``restarted`` where converged, with its forces
    and tangent."""
    if not cases:
        return []
    cases = list(cases)
    P = [port_coefficients(amps[ci], sys_.phases, sys_.H) for ci in cases]
    q_ports = np.array([sys_.E @ p for p in P])
    c, D, G = cs[cases], _operators(cs[cases]), _slow_flow(cs[cases], omegas[cases])
    X = [np.zeros((sys_.A, sys_.nf)) for _ in cases]
    state = sys_.evaluate(q_ports, D, X)
    norm = [np.linalg.norm(st[0]) for st in state]
    tau = np.full(len(cases), PTC_TAU)
    err, its, done = [np.inf] * len(cases), [0] * len(cases), [False] * len(cases)
    active = list(range(len(cases)))
    for _ in range(PTC_STEPS):
        if not active:
            break
        shifted = c[active] + G[active] / tau[active, None]
        steps = sys_.steps([state[a] for a in active], _operators(shifted), shifted, PTC_RTOL)
        trial = sys_.evaluate(q_ports[active], D[active], [X[a] + s for a, s in zip(active, steps)])
        still = []
        for a, s, st in zip(active, steps, trial):
            X[a], state[a] = X[a] + s, st
            its[a] += 1
            now = np.linalg.norm(st[0])
            # SER, the pseudo-time step shrinking by at most half where the residual grew
            tau[a] = min(tau[a] * max(norm[a] / max(now, 1e-300), 0.5), PTC_TAU_MAX)
            norm[a] = now
            err[a] = sys_.size(st[0], st[1], tol)
            if err[a] < tol and np.all(np.isfinite(X[a])):
                done[a] = True
            elif np.isfinite(err[a]):
                still.append(a)
        active = still
    return [Orbit(X[a], sys_.free, P[a], float(omegas[ci]), done[a], err[a], its[a],
                  forces=state[a][2], tangent=state[a][3], restarted=done[a]) for a, ci in enumerate(cases)]


def _rescue(sys_, amps, omegas, cs, tol, maxiter, ci, continuation, its: int = 0) -> "Orbit":
    """Case ``ci`` after its Newton and the pseudo-transient rescue failed (``its`` iterations
    so far, counted on): the continuation along the drive amplitude, then where it stalls part
    way up the restarts of :func:`_jump` (``solve_cases``)."""
    X = None
    for f in np.arange(1, continuation + 1) / continuation:
        start = None if X is None else X * (f / (f - 1 / continuation))
        o = sys_.newton(f * amps[ci][None], omegas[ci:ci + 1], cs[ci:ci + 1], tol, maxiter, [start])[0]
        its += o.iterations
        if not o.converged:
            break
        X = o.coefficients
    if not o.converged and X is not None:  # the continuation stalled part way up: a fold
        o, its = _jump(sys_, amps[ci], omegas[ci], cs[ci], tol, maxiter, o, its)
    o.iterations = its
    return o


# Past a fold of the response (a drive beyond the amplitude where the low branch of an opening
# material ends) neither Newton nor continuation in the amplitude can reach the orbit the packing
# jumps to: the continuation stalls at the fold. That orbit responds more strongly than the low
# branch did; Newton from the linear response at rest scaled up by these factors finds it
# (measured on the materials of rng seed 4012 of the accuracy study, docs/history/accuracy.md).
JUMP_SCALES = (2.0, 3.0)


def _jump(sys_, amps, omega, c, tol, maxiter, failed, its):
    """(orbit, iterations): Newton (``maxiter`` steps) at the full drive ``amps`` ``[3]`` from the
    linear start scaled by each of ``JUMP_SCALES`` until one converges, else ``failed`` (the
    iterations added)."""
    P = port_coefficients(amps, sys_.phases, sys_.H)
    x_lin = sys_.linear_starts([P], c[None])[0]
    for scale in JUMP_SCALES:
        o = sys_.newton(amps[None], np.array([omega]), c[None], tol, maxiter, [scale * x_lin])[0]
        its += o.iterations
        if o.converged:
            o.restarted = True
            return o, its
    return failed, its


# the flip mode's size in a period-doubling start, its largest displacement at t = 0 against the
# orbit's fundamental: 0.1 converged to the period-2 orbit on held4 #3 (0 stays on the period-1
# orbit, which also solves the period-2 equations; 0.3 did not converge there); the others are
# tried only where 0.1 fails
DOUBLING_SCALES = (0.1, 0.03, 0.3)


def tangent_samples(pos, k, diameter, lx, ly, ports, port_phases, o: Orbit, samples: int,
                    mixing="published", contact="harmonic") -> np.ndarray:
    """The free-free tangent stiffness ``[samples, nf, nf]`` along orbit ``o`` at ``samples``
    times a period (its own orbit: coefficients, ports; the packing ``pos``, stiffnesses ``k``
    and geometry as in :func:`solve_cases`)."""
    sys_ = _System(pos, k, diameter, lx, ly, ports, port_phases, o.harmonics, mixing, contact, samples)
    A = sys_.A
    return sys_.evaluate((sys_.E @ o.port_coefficients)[None], np.zeros((1, A, A)), [o.coefficients])[0][3]


def period_doubled(pos, k, diameter, lx, ly, ports, port_phases, o: Orbit, c2, mode, mixing="published",
                   contact="harmonic", tol: float = 1e-10, maxiter: int = MAXITER) -> Orbit | None:
    """The orbit of period 2T near orbit ``o`` (period T = 2 pi / omega, unstable through a
    multiplier near -1, a period doubling), or None where no start converges to one: harmonic
    balance at omega / 2 with twice o's harmonics (``c2`` ``[2H+1]``, the operator at the
    harmonics of omega / 2), the ports driven in its harmonic 2, Newton from o's coefficients
    in the even harmonics plus the flip mode ``mode`` ``[2 nf]`` ((y, y') at t = 0, a Floquet
    vector of o) in the first, at each of ``DOUBLING_SCALES`` of o's fundamental. A solution
    without odd harmonics is o itself, not taken. The result has ``period`` 2, ``omega`` half
    o's, its forces and tangent."""
    X1 = np.asarray(o.coefficients, float)
    c2 = np.asarray(c2, complex)
    if c2.ndim != 1 or len(c2) < 3:
        raise ValueError(f"c2 must be [H2+1] with H2 >= 2 (the operator at omega/2), got {c2.shape}")
    H2 = len(c2) - 1
    H1 = min((X1.shape[0] - 1) // 2, H2 // 2)  # o's harmonics that fit
    nf = X1.shape[1]
    vy, vv = np.asarray(mode, float)[:nf], np.asarray(mode, float)[nf:]
    W = o.omega / 2
    sys_ = _System(pos, k, diameter, lx, ly, ports, port_phases, H2, mixing, contact, None)
    P2 = np.zeros((2 * H2 + 1, o.port_coefficients.shape[1]))
    X0 = np.zeros((2 * H2 + 1, nf))
    X0[0], P2[0] = X1[0], o.port_coefficients[0]
    for h in range(1, H1 + 1):  # harmonic h of omega is harmonic 2h of omega / 2
        X0[4 * h - 1], X0[4 * h] = X1[2 * h - 1], X1[2 * h]
        P2[4 * h - 1], P2[4 * h] = o.port_coefficients[2 * h - 1], o.port_coefficients[2 * h]
    # the mode's displacement at t = 0 sets its size; where that is nil (a mode all velocity at
    # t = 0) its amplitude over the cycle, max sqrt(vy^2 + (vv / W)^2), does
    ref = float(np.abs(vy).max())
    if ref <= 1e-3 * float(np.abs(vv).max()) / W:
        ref = float(np.sqrt(vy ** 2 + (vv / W) ** 2).max())
    if not ref > 0:
        return None
    size = float(np.abs(X1[1:3]).max()) / ref
    for eps in DOUBLING_SCALES:
        X = X0.copy()
        X[1] += eps * size * vy  # y(t) = vy cos(W t) + vv / W sin(W t): (vy, vv) at t = 0
        X[2] += eps * size * vv / W
        r = sys_.newton(None, np.array([W]), c2[None], tol, maxiter, [X], P=[P2])[0]
        odd = np.abs(r.coefficients[1::4]).max() + np.abs(r.coefficients[2::4]).max()
        if r.converged and odd > 1e-6 * np.abs(r.coefficients).max():
            r.period = 2
            r.iterations += o.iterations
            return r
    return None


def step_cases(pos, k, diameter, lx, ly, ports, port_phases, omega, c, starts, mixing="published",
               contact="harmonic", samples: int | None = None, accept: float = 1e-6, tol: float = 1e-10,
               maxiter: int = MAXITER) -> list[Orbit]:
    """The orbits of a nearby operator ``c`` from ``starts`` (converged :class:`Orbit`s of the
    same packing and drives; ``omega``, ``c`` as in :func:`solve_cases`): one Newton step (no
    force evaluation where a start has its forces and tangent stored, else they are evaluated
    again: the same state, to the same bits), then one evaluation of the forces alone; a case
    whose residual is then at most ``accept`` is done, the others go on with Newton to ``tol``
    (evaluated again, with their tangents). The step's error is second order in the change:
    from the discrete orbit to the continuous one (a change of ~1e-3) it usually leaves ~1e-7 of
    residual; where a contact's switching moves, more (measured, docs/history/accuracy.md). ``samples``
    as in :func:`solve_cases` (where no start has its tangent). No forces or tangent are kept
    on the orbits returned."""
    starts = list(starts)
    H = starts[0].harmonics
    N = samples
    for o in starts:
        if o.tangent is not None:
            N = len(o.tangent)
    omegas, cs = _per_case(omega, c, len(starts))
    sys_ = _System(pos, k, diameter, lx, ly, ports, port_phases, H, mixing, contact, N)
    D = _operators(cs)
    q_ports = np.array([sys_.E @ o.port_coefficients for o in starts])
    states = [None if o.tangent is None or o.forces is None or len(o.tangent) != sys_.N else sys_.restate(o, Dc)
              for o, Dc in zip(starts, D)]
    again = [i for i, st in enumerate(states) if st is None]
    if again:
        for i, st in zip(again, sys_.evaluate(q_ports[again], D[again], [starts[i].coefficients for i in again])):
            states[i] = st
    steps = sys_.steps(states, D, cs, STEP_RTOL)
    X = [o.coefficients + dx for o, dx in zip(starts, steps)]
    # the forces alone: a case accepted needs no tangent (the Hessians were ~90% of an
    # evaluation), one not accepted is evaluated again where its Newton starts
    after = sys_.evaluate(q_ports, D, X, tangent=False)
    out = []
    for o, x, st, w in zip(starts, X, after, omegas):
        err = sys_.size(st[0], st[1], tol)
        out.append(Orbit(x, o.free, o.port_coefficients, float(w), o.converged and err <= accept, err, 1))
    rest = [i for i, o in enumerate(out) if starts[i].converged and not o.converged]
    if rest:
        more = sys_.newton(None, omegas[rest], cs[rest], tol, maxiter, [out[i] for i in rest],
                           P=[starts[i].port_coefficients for i in rest])
        for i, o in zip(rest, more):
            o.iterations += 1
            out[i] = o
    for o in out:
        o.forces = o.tangent = None
    return out


def _per_case(omega, c, nc: int) -> tuple[np.ndarray, np.ndarray]:
    """(omegas [nc], c [nc, H+1]) from one or per-case values."""
    omegas = np.broadcast_to(np.asarray(omega, float), (nc,)).copy()
    cs = np.asarray(c, complex)
    cs = np.broadcast_to(cs, (nc, cs.shape[-1])).copy() if cs.ndim == 1 else cs
    if cs.shape[0] != nc:
        raise ValueError(f"c must be [H+1] or [{nc}, H+1], got {cs.shape}")
    return omegas, cs


def _operators(cs: np.ndarray) -> np.ndarray:
    """[nc, 2H+1, 2H+1]: :func:`dynamic_operator` of each case."""
    return np.array([dynamic_operator(cc) for cc in cs])


def _at_rest_solve(pre, r: np.ndarray) -> np.ndarray:
    """``[b, A, nf]``: the Jacobian at rest applied inversely to r ``[b, A, nf]``, harmonic by
    harmonic in complex form (z = a - i b), in the eigenbasis of the tangent at rest: ``pre`` =
    (Q ``[nf, nf]``, 1 / (lambda + c_h) ``[b, H+1, nf]``) (``_System._inverse``). Q is real, so
    it acts on the coefficient rows as they are: two products of all rows at once in place of
    one complex product per case and harmonic."""
    Q, d = pre
    b, A, nf = r.shape
    rq = np.matmul(r, Q)  # each row in the eigenbasis (Q^T r_row)
    out = np.empty((b, A, nf))
    out[:, 0] = rq[:, 0] * d[:, 0].real
    z = (rq[:, 1::2] - 1j * rq[:, 2::2]) * d[:, 1:]
    out[:, 1::2] = z.real
    out[:, 2::2] = -z.imag
    return np.matmul(out, Q.T)


def gmres_cases(apply, precondition, b: np.ndarray, rtol: float, restart: int = 60,
                cycles: int = GMRES_CYCLES) -> np.ndarray:
    """x ``[c, n]`` with ``A_i x_i = b_i`` for c independent systems (``b`` ``[c, n]``), each
    to a true residual ``|b_i - A_i x_i| <= rtol |b_i|``: right-preconditioned GMRES, each
    system in its own Krylov space, the products of all systems still iterating evaluated in
    one call. ``apply(idx, V)`` and ``precondition(idx, V)`` map ``V`` ``[len(idx), n]`` for
    the systems ``idx`` (ascending; the preconditioner M ~ A^-1 fixed). Classical Gram-Schmidt
    twice (batched products instead of one per basis vector), Givens rotations per system."""
    b = np.asarray(b, float)
    c, n = b.shape
    x = np.zeros((c, n))
    goal = rtol * np.linalg.norm(b, axis=1)
    r = b
    m = min(restart, n)
    for cycle in range(cycles):
        if cycle:
            r = b - apply(np.arange(c), x)
        beta = np.linalg.norm(r, axis=1)
        act = np.flatnonzero(beta > goal)
        if not len(act):
            break
        V = np.zeros((c, m + 1, n))  # zeros: a system stopped early leaves its later rows unset
        V[act, 0] = r[act] / beta[act, None]
        rot = {i: [] for i in act}  # per system: its Givens rotations (cos, sin)
        R = {i: np.zeros((m, m)) for i in act}  # the rotated Hessenberg matrix, upper triangular
        g = {i: [float(beta[i])] for i in act}  # beta e1 rotated
        size = np.zeros(c, int)  # Krylov dimension each system stopped at
        for j in range(m):
            W = apply(act, precondition(act, V[act, j]))
            Vj = V[act, :j + 1]
            h = np.matmul(Vj, W[:, :, None])[:, :, 0]
            W -= np.matmul(h[:, None, :], Vj)[:, 0]
            h2 = np.matmul(Vj, W[:, :, None])[:, :, 0]  # once more: CGS loses orthogonality, CGS2 not
            W -= np.matmul(h2[:, None, :], Vj)[:, 0]
            h += h2
            hn = np.linalg.norm(W, axis=1)
            V[act, j + 1] = W / np.where(hn > 0, hn, 1.0)[:, None]
            keep = []
            for a, i in enumerate(act):
                col = h[a].tolist()
                for k, (cs, sn) in enumerate(rot[i]):
                    col[k], col[k + 1] = cs * col[k] + sn * col[k + 1], cs * col[k + 1] - sn * col[k]
                last = float(hn[a])
                mag = math.hypot(col[j], last)
                cs, sn = (1.0, 0.0) if mag == 0 else (col[j] / mag, last / mag)
                rot[i].append((cs, sn))
                col[j] = mag
                R[i][:j + 1, j] = col
                gj = g[i][j]
                g[i][j:] = [cs * gj, -sn * gj]
                if abs(g[i][j + 1]) <= goal[i] or last <= 1e-14 * mag or j == m - 1:
                    size[i] = j + 1
                else:
                    keep.append(a)
            act = act[keep]
            if not len(act):
                break
        idx = np.flatnonzero(size)
        ys = np.zeros((len(idx), m))
        for a, i in enumerate(idx):
            k = size[i]
            ys[a, :k] = scipy.linalg.solve_triangular(R[i][:k, :k], np.array(g[i][:k]))
        x[idx] += precondition(idx, np.matmul(ys[:, None, :], V[idx, :m])[:, 0])
        if np.all(size[idx] < m):  # every system reached its residual within one cycle
            break
    return x


_PACKINGS: OrderedDict = OrderedDict()  # {packing: [_Forces, K_ff at rest, its eigh]}, the last few


class _System:
    """What the Newton iterations of one packing and drive geometry share: the time samples and
    Galerkin projection, the ports' motion, the forces and the preconditioner. Every case may
    have its own frequency and operator: in the sample index the basis does not depend on
    omega (t_s = 2 pi s / (N omega), so h omega t_s = 2 pi h s / N)."""

    def __init__(self, pos, k, diameter, lx, ly, ports, port_phases, H, mixing, contact, samples):
        n = len(k)
        N = samples or max(32, 8 * H)
        if N < 4 * H + 1:
            raise ValueError(f"samples must be at least 4H+1 = {4 * H + 1}, got {N}")
        self.n, self.N, self.H, self.A = n, N, H, 2 * H + 1
        self.ports = np.asarray(ports, int)
        self.phases = port_phases
        self.free = np.setdiff1d(np.arange(2 * n), np.concatenate([2 * self.ports, 2 * self.ports + 1]))
        self.nf = len(self.free)
        self.E = basis(np.arange(N) / N, 2 * math.pi, H)  # [N, A]
        w = np.full(self.A, 2.0 / N)
        w[0] = 1.0 / N
        self.Ew = (self.E * w).T  # [A, N]: the Galerkin projection
        self.q0 = np.asarray(pos, float).ravel()
        # per packing, kept for its next solves: the forces (their stacks per batch size), the
        # tangent at rest and its eigendecomposition (the preconditioner of every operator)
        key = (self.q0.tobytes(), np.asarray(k, float).tobytes(), diameter, lx, ly, mixing, contact,
               self.free.tobytes())
        if key not in _PACKINGS:
            _PACKINGS[key] = [_Forces(k, diameter, lx, ly, mixing, contact, self.q0), None, None]
            if len(_PACKINGS) > 2:  # the start and the correction are of the same packing
                _PACKINGS.popitem(last=False)
        self._packing = _PACKINGS[key]
        self.forces = self._packing[0]
        # round-off floor of the residual: the contact forces themselves are O(k strain / D) at
        # every sample, and summing them leaves ~1e-16 of that (reached at tiny amplitudes)
        self.floor = 1e-13 * float(np.max(k)) / diameter

    def evaluate(self, q_ports, D, Xs, tangent: bool = True):
        """(R [A, nf], D X, Galerkin forces F(X) [A, nf], tangent [N, nf, nf] or None without
        ``tangent``) of each case at X ``[b, A, nf]``, its ports at ``q_ports`` ``[b, N, 3]`` and
        operator ``D`` ``[b, A, A]``."""
        n, N, free, nf = self.n, self.N, self.free, self.nf
        Xs = np.asarray(Xs)
        b = len(Xs)
        Q = np.tile(self.q0, (b * N, 1)).reshape(b, N, 2 * n)
        Q[:, :, free] += np.matmul(self.E, Xs)
        Q[:, :, 2 * self.ports] += q_ports
        f, kff = self.forces.at(Q.reshape(-1, 2 * n), keep=free, hessian=tangent)
        F = np.matmul(self.Ew, f.reshape(b, N, 2 * n)[:, :, free])
        kff = [None] * b if kff is None else kff.reshape(b, N, nf, nf)
        DX = np.matmul(D, Xs)
        return [(DX[r] - F[r], DX[r], F[r], kff[r]) for r in range(b)]

    def restate(self, o: Orbit, D):
        """:meth:`evaluate`'s state of orbit ``o`` under operator ``D`` from its stored forces."""
        DX = D @ o.coefficients
        return DX - o.forces, DX, o.forces, o.tangent

    def size(self, R, DX, tol):
        return float(np.abs(R).max() / max(np.abs(DX).max(), self.floor / tol, 1e-300))

    def _at_rest(self):
        """(K_ff, K_fp) at rest: the free-free tangent and the free rows' coupling to the ports'
        x ``[nf, 3]``."""
        if self._packing[1] is None:
            h = self.forces.at(self.q0[None])[1][0]
            self._packing[1] = (h[np.ix_(self.free, self.free)], h[np.ix_(self.free, 2 * self.ports)])
        return self._packing[1]

    def linear_starts(self, P, cs) -> np.ndarray:
        """``[b, A, nf]``: the linear response at rest to the ports' motion ``P`` (``[A, 3]`` per
        case) under operators ``cs`` ``[b, H+1]``: what Newton's first step from zero gives, to
        the nonlinearity of the ports' own contacts, without evaluating the orbit at zero."""
        kfp = self._at_rest()[1]
        return _at_rest_solve(self._inverse(cs), -np.matmul(np.asarray(P), kfp.T))

    def _inverse(self, cs):
        """(Q, 1 / (lambda + c_h) ``[b, H+1, nf]``): per case, the exact inverse of the Jacobian at
        rest (K constant over the period), harmonic by harmonic: (K_ff + c_h) dz = r_z, from the
        eigendecomposition K_ff = Q diag(lambda) Q^T kept for the packing's later solves (the
        start's, the correction's and each omega's operators), in place of one complex inverse
        per operator and harmonic (measured 1-3% less CPU for the orbit start)."""
        if self._packing[2] is None:
            k0 = self._at_rest()[0]
            self._packing[2] = np.linalg.eigh(0.5 * (k0 + k0.T))
        lam, Q = self._packing[2]
        return Q, 1.0 / (lam[None, None, :] + np.asarray(cs)[:, :, None])

    def steps(self, states, D, cs=None, rtol: float = GMRES_RTOL):
        """The Newton steps ``[A, nf]`` of several cases from their states: :func:`gmres_cases`,
        each case in its own Krylov space (one shared GMRES on the block-diagonal system took
        the iterations of its hardest case, about twice the others') and its right-hand side
        scaled to unit norm, solved to ``rtol`` of its own residual. ``D`` ``[b, A, A]``; ``cs``
        ``[b, H+1]`` for the preconditioner (default: from D)."""
        b, A, nf = len(states), self.A, self.nf
        if cs is None:
            cs = np.concatenate([D[:, :1, 0], D[:, 1::2, 1::2].diagonal(axis1=1, axis2=2)
                                 + 1j * D[:, 1::2, 2::2].diagonal(axis1=1, axis2=2)], axis=1)
        # the samples' tangent stiffnesses as stacks of small dense matrices (measured faster
        # than a block-diagonal sparse matrix, whose assembly costs more than the products it
        # saves), one product per case on its own stack: copying them into one stack took 0.6 ms
        # a solve, 12% of the orbit start
        kffs = [st[3] for st in states]  # [N, nf, nf] each
        E, Ew = self.E, self.Ew
        Q, dinv = self._inverse(cs)

        def jv(idx, v):
            v = v.reshape(len(idx), A, nf)
            x = np.matmul(E, v)  # [c, N, nf] at the samples
            kv = np.empty_like(x)
            for a, i in enumerate(idx):
                np.matmul(kffs[i], x[a, :, :, None], out=kv[a, :, :, None])
            return (np.matmul(D[idx], v) + np.matmul(Ew, kv)).reshape(len(idx), -1)

        def precondition(idx, r):
            return _at_rest_solve((Q, dinv[idx]), r.reshape(len(idx), A, nf)).reshape(len(idx), -1)

        scale = np.array([max(np.linalg.norm(st[0]), 1e-300) for st in states])
        rhs = -np.array([st[0].ravel() / sc for st, sc in zip(states, scale)])
        step = gmres_cases(jv, precondition, rhs, rtol)
        return [st * sc for st, sc in zip(step.reshape(b, A, nf), scale)]

    def newton(self, amps, omegas, cs, tol, maxiter, starts=None, P=None) -> list[Orbit]:
        """Newton with backtracking from ``starts`` (per case None, X or an Orbit) for drives
        ``amps`` ``[c, 3]`` (or their port coefficients ``P``, [A, 3] per case) at ``omegas``
        ``[c]`` with operators ``cs`` ``[c, H+1]``."""
        if P is None:
            P = [port_coefficients(a, self.phases, self.H) for a in amps]  # [A, 3] each
        nc = len(P)
        q_ports = np.array([self.E @ p for p in P])  # [c, N, 3]
        D = _operators(cs)
        starts = [None] * nc if starts is None else list(starts)
        X = [None] * nc
        state = [None] * nc  # (R, DX, F, kff) per case
        fresh = []
        for ci, st in enumerate(starts):
            if isinstance(st, Orbit) and st.tangent is not None and len(st.tangent) == self.N:
                X[ci] = np.array(st.coefficients, float)
                state[ci] = self.restate(st, D[ci])
                continue
            X[ci] = None if st is None else np.array(getattr(st, "coefficients", st), float)
            fresh.append(ci)
        cold = [ci for ci in fresh if X[ci] is None]
        if cold:  # from rest: start on the linear response (Newton's first step from zero)
            for ci, x in zip(cold, self.linear_starts([P[ci] for ci in cold], cs[cold])):
                X[ci] = x
        if fresh:
            for ci, s in zip(fresh, self.evaluate(q_ports[fresh], D[fresh], [X[ci] for ci in fresh])):
                state[ci] = s
        err = [np.inf] * nc
        its = [0] * nc
        seen = [[] for _ in range(nc)]  # err after each step, for the stall rule
        done = [False] * nc
        active = list(range(nc))
        for _ in range(maxiter):
            if not active:
                break
            now = {ci: self.size(state[ci][0], state[ci][1], tol) for ci in active}
            # inexact Newton (forcing): far from the orbit the step need not be solved further
            # than the residual will fall (quadratic convergence: to err^2), near it to GMRES_RTOL
            rtol = max(GMRES_RTOL, min(1e-2, min(now.values())))
            steps = dict(zip(active, self.steps([state[ci] for ci in active], D[active], cs[active], rtol)))
            norms = {ci: np.linalg.norm(state[ci][0]) for ci in active}
            before = {ci: state[ci][3] for ci in active}
            # a step that quadratic convergence will take below tol (from err <= sqrt(tol))
            # is evaluated for its forces alone (the tangents are ~90% of an evaluation): the
            # orbit keeps the tangent of the iterate before, which is what a step to a nearby
            # operator needs (step_cases: its error is of second order, and it is checked)
            last = {ci: now[ci] <= math.sqrt(tol) for ci in active}
            alpha = {ci: 1.0 for ci in active}
            trial = list(active)
            # backtracking on the residual norm, the cases still searching evaluated together;
            # a shortened step is tried on its forces alone, and the one taken gets its tangent
            # below (the same bits as evaluated with it: a stalled attempt halved its step up to
            # ten times a Newton step, each with the tangents)
            while trial:
                res = {}
                for forces_only in (False, True):
                    part = [ci for ci in trial if (last[ci] or alpha[ci] < 1.0) == forces_only]
                    if part:
                        res.update(zip(part, self.evaluate(q_ports[part], D[part],
                                                           [X[ci] + alpha[ci] * steps[ci] for ci in part],
                                                           tangent=not forces_only)))
                again = []
                for ci in trial:
                    st = res[ci]
                    if np.linalg.norm(st[0]) < norms[ci] or alpha[ci] < 1e-3:
                        X[ci] = X[ci] + alpha[ci] * steps[ci]
                        state[ci] = st
                    else:
                        alpha[ci] *= 0.5
                        again.append(ci)
                trial = again
            shortened = {ci for ci in active if alpha[ci] < 1.0 and not last[ci]}
            still = []
            for ci in active:
                its[ci] += 1
                err[ci] = self.size(state[ci][0], state[ci][1], tol)
                seen[ci].append(err[ci])
                if err[ci] < tol and np.all(np.isfinite(X[ci])):
                    done[ci] = True
                    if state[ci][3] is None and ci not in shortened:
                        state[ci] = state[ci][:3] + (before[ci],)
                elif not (len(seen[ci]) > STALL_STEPS and err[ci] > STALL_FALL * seen[ci][-1 - STALL_STEPS]):
                    still.append(ci)
            # predicted last, and not, or taken shortened (done or going on): evaluated again
            short = [ci for ci in active if state[ci][3] is None and (ci in still or (done[ci] and ci in shortened))]
            if short:
                for ci, st in zip(short, self.evaluate(q_ports[short], D[short], [X[ci] for ci in short])):
                    state[ci] = st
            active = still
        return [Orbit(X[ci], self.free, P[ci], float(omegas[ci]), done[ci], err[ci], its[ci],
                      forces=state[ci][2], tangent=state[ci][3]) for ci in range(nc)]


def orbit_gains(orbits, output: int, free: np.ndarray, amplitude: float, cases) -> np.ndarray:
    """Gains ``[len(orbits)]``: |fundamental of the output's x| over the ports' drive amplitudes
    (the published denominator, as ``granwork.measure.gains``), one orbit per case."""
    col = int(np.flatnonzero(free == 2 * output)[0])
    out = []
    for o, case in zip(orbits, cases):
        denom = amplitude * (1 + int(case[0]) + int(case[1]))
        out.append(abs(o.at_drive()[col]) / denom)
    return np.array(out)
