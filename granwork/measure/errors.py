"""Each result's own error bar: an estimate of its worst gain error against the converged model.

The measure is the accuracy benchmark's, e = |G - G_conv| / max(G_conv, 0.1) (``granwork bench
accuracy``), worst over the four cases. An MD run of the discretised equations is off by three
things, each estimated from what the run itself saw:

* the transient left after the settle. A warm-started run starts on the linear steady state; the
  MD gains' departure from it (``dev``, |G_MD - G_linear,discrete|) is the size of the nonlinear
  transient at t = 0, which decays at the slowest rate of the damped packing (``decay_rate``:
  B/2m when every mode is underdamped, slower for overdamped modes at large B). Where contacts
  open the decay is slower than the linearised rate: measured on the tuning materials, no slower
  than 0.7 of it (``DECAY_MARGIN``). A run from rest starts a whole response away (``dev`` = G).
* what the window itself shows: the gains of its two halves (whole periods each) differ by the
  transient and leakage still in it (``drift``).
* the time step. The linear correction removes the linear part exactly; the rest is O(dt^2)
  (measured from D/40 to D/160 on the opening materials), about sqrt(dev) (omega dt)^2 (between
  0.1 and 3 times it where dev >= 0.01; the kink of the contact force at touching makes it grow
  slower than dev); a run without the correction keeps the linear part,
  |G_linear - G_linear,discrete|, and the published lagged damping about twice that.

Constants: tuned on 12 random 5 x 6 materials (seed 12 of ``bench.speed.random_materials``:
indices 4, 6, 12, 14, 17, 20, 29, 30 open contacts, 0-3 do not) at omega 10 and 20, settles 2 ... 20
and D/40 ... D/160 (648 runs against D/640 truth): the estimate bounds the error in 644 of them,
the exceptions settle 2 time units, which no preset uses. Checked on held-out materials by
``granwork bench accuracy``.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg
import scipy.sparse.linalg

DECAY_MARGIN = 0.7  # the slowest measured decay where contacts open, as a fraction of the linear rate
TRANSIENT_FACTOR = 1.5  # the transient's projection on the window against its size at t = 0 (measured <= 1.2)
DRIFT_FACTOR = 1.0  # error left against the difference of the window's halves
DT_FACTOR = 4.0  # nonlinear time-step error / (sqrt(dev) (omega dt)^2), measured <= 3 for dev >= 0.04
DT_KNEE = 0.04  # below it the nonlinear time-step error goes as dev itself (20 dev (omega dt)^2)
FLOOR = 5e-5  # what the window cannot see (the truth's own uncertainty, D/320 against D/640, is <= 2e-5)
# a run started on its nonlinear orbit (Model.orbit_start) is corrected by G_orbit - G_orbit,discrete;
# what that leaves is a fraction of the correction's nonlinear part, |that - (G_linear - G_linear,discrete)|:
# 0.5 with orbits of 4 harmonics, 0.25 with 8 (orbit.START_HARMONICS): on the 33 materials of the
# accuracy study at omega 10 and 20 (66 cases) the rest of the estimate alone bounded every case
# whose nonlinear part was above 1e-5, and 0.5 left the estimate above 10x the error (and 1e-3)
# in 10 cases, 0.25 in 3
ORBIT_CORRECTION_FACTOR = 0.25
PUBLISHED_DT_FACTOR = 2.0  # the lagged damping's first-order error against fix viscous's (README, Accuracy)


def scale(truth_like: np.ndarray) -> np.ndarray:
    """The benchmark's normalisation max(G, 0.1), same shape as the gains."""
    return np.maximum(np.asarray(truth_like, float), 0.1)


def relative(a: np.ndarray, b: np.ndarray, ref: np.ndarray) -> float:
    """max |a - b| / max(ref, 0.1) over the cases (arrays of one shape)."""
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)) / scale(ref)))


_DENSE_EIGEN_MAX = 400  # free DOFs; above, the sparse shift-invert


def decay_rate(H, mass: float, damping: float, free: np.ndarray) -> float:
    """Slowest decay rate of the damped linear packing: min over the free modes of
    Re(B/2m - sqrt(B^2/4m^2 - w_j^2)), w_j^2 the eigenvalues of H_ff / m. ``H`` [2n, 2n] (dense or
    sparse), ``free`` the free DOF indices. B/2m when every mode is underdamped."""
    g = damping / (2 * mass)
    if hasattr(H, "toarray") and len(free) > _DENSE_EIGEN_MAX:
        # only the lowest mode matters: shift-invert about zero, not a dense eigendecomposition
        # (which was most of a 40 x 40 evaluation)
        hff = H.tocsr()[free][:, free].tocsc() / mass
        scale = float(np.abs(hff.diagonal()).max())
        lam0 = float(scipy.sparse.linalg.eigsh(hff, k=1, sigma=-1e-9 * scale, which="LM",
                                               return_eigenvectors=False)[0])
    else:
        H = H.toarray() if hasattr(H, "toarray") else np.asarray(H)
        lam0 = float(scipy.linalg.eigvalsh(H[np.ix_(free, free)] / mass, subset_by_index=[0, 0])[0])
    w2 = max(lam0, 0.0)
    return g - math.sqrt(g * g - w2) if w2 < g * g else g


def transient(dev: float, settle: float, rate: float) -> float:
    """Estimated transient left after ``settle`` time units, from its size ``dev`` at t = 0."""
    return TRANSIENT_FACTOR * dev * math.exp(-DECAY_MARGIN * rate * settle)


def timestep(dev: float, omega: float, dt: float, corrected: bool, linear_part: float,
             scheme: str) -> float:
    """Estimated time-step error: nonlinear part (dev (omega dt)^2), plus the linear part
    ``linear_part`` = |G_linear - G_linear,discrete| where no correction removed it."""
    e = DT_FACTOR * dev / math.sqrt(max(dev, DT_KNEE)) * (omega * dt) ** 2
    if not corrected:
        e += linear_part * (PUBLISHED_DT_FACTOR if scheme == "published" else 1.0)
    return e


Q_MAX = 0.95  # per window lag: a drift that does not decay is taken to decay this slowly
SIGNIFICANT = 1e-3  # a window-to-window change below it (benchmark's measure) is leakage, not a drift
OPENING = 1.0  # opening ratio above which the linear decay rate is not trusted against the windows
# changes of opposite sign up to this ratio are a swing; a change far larger than the one before it
# (whatever its sign) is a drift setting in, e.g. a run leaving a slowly unstable orbit
SWING_MAX = 3.0


def window_tail(g: np.ndarray, lag: float, rate: float, ref: np.ndarray, dev: np.ndarray, settle: float,
                opening_ratio: float) -> np.ndarray:
    """The transient [4] left in the latest of three windows of one length whose gains ``g``
    [3, 4] (g[0] the latest) end ``lag`` time units apart, where the windows contradict the decay
    model; 0 where they do not. ``ref`` [4] the reported gains, ``dev`` [4] the departure from
    the linear steady state (``transient``), ``rate`` the linear decay rate.

    Where contacts open a disk can be held only part of the period, and the slowest mode of the
    averaged packing can be far slower than the linearised one (held-out material seed 1012 #18
    at omega 20 decays at 0.04 against 0.5 per time unit, and from the linear warm start some
    runs drift away from it at a near-constant rate for several time units). The windows see
    that: their change d1 = g[0] - g[1] (d0 = g[1] - g[2]) shrinks at under half the decay
    model's rate, or does not shrink at all (|d1| >= |d0|). There the transient
    is |d1| q / (1 - q), q the measured d1 / d0 where it shrinks (never faster than the model's
    exp(-DECAY_MARGIN rate lag)), else Q_MAX. Where the change turns sign (d1 d0 < 0) and
    r = |d1 / d0| < ``SWING_MAX`` the windows swing about the steady state instead of approaching
    it (held-out material seed 3012 #12 at omega 10: +-1.5e-3 from window to window, r = 1.6, the
    whole window 4e-6 from the truth): as a geometric sequence of ratio -r the latest window is
    |d1| r / (1 + r) from its limit for r < 1, and from the middle of the swing for r >= 1; under
    |d1| either way, where the monotone rule's Q_MAX gives 19 |d1|.
    Below the opening ratio ``OPENING``, or a change under ``SIGNIFICANT``, the windows'
    differences are leakage of the linear transient and the model is kept."""
    g = np.asarray(g, float)
    sc = scale(ref)
    d1, d0 = (g[0] - g[1]) / sc, (g[1] - g[2]) / sc
    qlin = math.exp(-DECAY_MARGIN * rate * lag)
    grows = np.abs(d1) >= np.abs(d0)
    r = np.abs(d1) / np.maximum(np.abs(d0), 1e-300)
    q = np.clip(np.where(grows, Q_MAX, r), qlin, Q_MAX)
    slow = np.abs(d1) > math.sqrt(qlin) * np.abs(d0)  # decays at under half the model's rate
    doubt = (opening_ratio > OPENING) & (np.abs(d1) > SIGNIFICANT) & (grows | slow)
    swing = (d1 * d0 < 0) & (r < SWING_MAX)
    left = np.where(swing, np.abs(d1) * r / (1 + r), np.abs(d1) * q / (1 - q))
    return np.where(doubt, left, 0.0)


def md_estimate(dev: float, drift: float, settle: float, rate: float, omega: float, dt: float,
                corrected: bool = True, linear_part: float = 0.0, scheme: str = "second-order",
                spectral_gap: float = 0.0, tail: float = 0.0) -> float:
    """The error estimate of one MD run at one omega (all arguments in the benchmark's measure,
    times in time units). ``spectral_gap``: |G_fft - G_projection| where the FFT was used;
    ``tail``: the transient the run's own windows show is left (``window_tail``), which replaces
    the decay model's where it is larger (the decay was slower than the model's)."""
    return (max(transient(dev, settle, rate), tail) + DRIFT_FACTOR * drift
            + timestep(dev, omega, dt, corrected, linear_part, scheme) + spectral_gap + FLOOR)


# A linear result whose estimate is above this is not trusted (engine auto sends it to MD; the port
# screen and the memetic port moves rank it after every trusted one). 0.02 is a drive at about 0.8
# of the amplitude at which a contact first opens: beyond it the linear gains drift from MD by up
# to 1.2 (ratio - 0.8), measured on the tuning materials of the accuracy study.
LINEAR_TRUST = 0.02


def linear_estimate(opening_ratio: float) -> float:
    """The linear engine's error estimate from A / A_open (the drive against the amplitude at which
    the linear response first opens a contact, ``granwork.linear.packing.opening_amplitude``).
    Below opening the error is the geometric nonlinearity, measured <= 0.017 ratio on the tuning
    materials; above it the MD departs by up to 0.6 (ratio - 0.8) there (up to 110% at ratio 1.8).
    An estimate, not a bound, where contacts open: only MD knows there."""
    e = 0.02 * opening_ratio
    if opening_ratio > 0.8:
        e = max(e, 1.2 * (opening_ratio - 0.8))
    return e
