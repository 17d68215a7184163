"""The linear steady state of the *discretised* equations that LAMMPS integrates.

With fix viscous (``half-step`` and ``second-order``), velocity Verlet is, in Stormer form,

    m' (x^{n+1} - 2 x^n + x^{n-1}) / dt^2 + B (x^n - x^{n-1}) / dt = F(x^n)

(m' = m, or m + B dt/2 for ``second-order``: ``granwork.system.model.effective_mass``). For x^n = Im(u z^n),
z = exp(i omega dt), the linearised recurrence is (K + c) u = -K_fp u_ports with the scalar

    c = m' (2 cos(omega dt) - 2) / dt^2 + B (1 - exp(-i omega dt)) / dt,

which tends to -m omega^2 + i omega B as dt -> 0. Two uses:
* warm start on the discrete steady state (``initial_states``), so the run starts exactly
  periodic in the linear model and only the nonlinear transient is left to decay (from rest the
  transient decays as exp(-B t / 2m): about 20 time units to fall below 1e-4 of the signal);
* linear correction of the time-step error: G = G_MD + (G_linear - G_linear,discrete) removes the
  linear part of the discretisation error exactly, leaving the nonlinear-times-dt^2 cross terms.
"""
from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from granwork.linear import packing as linear
from granwork.system.drive import CASES, Scene, drive_omegas, scene_omegas
from granwork.system.material import Material
from granwork.system.model import Model, effective_mass
from granwork.system.contact import law as contact_law

SCHEMES = ("half-step", "second-order")

# One MD evaluation asks for the same linear analysis of its packing several times (the adaptive
# analysis, the warm start, the time-step correction of the whole window and of each half); the
# Hessians and responses of the last few packings are kept, keyed by everything they depend on.
_KEPT: OrderedDict = OrderedDict()  # key -> (value, bytes)
_KEPT_SIZE = 24
_KEPT_BYTES = 32 * 2**20  # a 100 x 100 packing's Hessian and responses are a few MB each


def _nbytes(a) -> int:
    if isinstance(a, np.ndarray):
        return a.nbytes
    return sum(getattr(a, f).nbytes for f in ("data", "indices", "indptr") if hasattr(a, f))


def _kept(key, make):
    """``make()`` remembered under ``key`` (read-only arrays: callers share them)."""
    hit = _KEPT.get(key)
    if hit is not None:
        _KEPT.move_to_end(key)
        return hit[0]
    value = make()
    for a in ([value] if isinstance(value, np.ndarray) else
              [getattr(value, f) for f in ("data", "indices", "indptr") if hasattr(value, f)]):
        a.flags.writeable = False
    size = _nbytes(value) + len(key[-1])
    _KEPT[key] = (value, size)
    total = sum(v[1] for v in _KEPT.values())
    while len(_KEPT) > 1 and (len(_KEPT) > _KEPT_SIZE or total > _KEPT_BYTES):
        total -= _KEPT.popitem(last=False)[1][1]
    return value


def _hessian_key(m: Material, model: Model, positions: np.ndarray) -> tuple:
    """What a packing's Hessian depends on (not the drive, the damping or the run's length)."""
    lat = m.lattice
    return ("H", m.stiffness, lat.diameter, lat.lx, lat.ly, model.mixing, contact_law(model),
            np.ascontiguousarray(positions, float).tobytes())


def hessian(m: Material, model: Model, positions: np.ndarray):
    """The packing's Hessian at ``positions`` [n, 2] (``linear.packing._hessian_auto``), kept."""
    lat = m.lattice
    return _kept(_hessian_key(m, model, positions),
                 lambda: linear._hessian_auto(np.asarray(positions, float), m.k, lat.diameter, lat.lx, lat.ly,
                                              model.mixing, contact_law(model)))


def mass_and_damping(model: Model, m: Material, omega: float) -> tuple[float, float]:
    """(m_eff, B_eff) with -omega^2 m_eff + i omega B_eff = c, the discrete scheme's operator."""
    if model.damping_scheme not in SCHEMES:
        raise ValueError(f"no discrete linear model for the {model.damping_scheme!r} damping scheme")
    dt = model.timestep(m.lattice)
    mp = effective_mass(model, m.lattice)
    th = omega * dt
    c = mp * (2 * math.cos(th) - 2) / dt**2 + model.damping * (1 - complex(math.cos(th), -math.sin(th))) / dt
    return -c.real / omega**2, c.imag / omega


def responses(m: Material, model: Model, positions: np.ndarray, omegas, discrete: bool) -> np.ndarray:
    """Complex responses ``[n_omega, 4, n, 2]`` (x = Im(u e^{i w t})) of the continuous or discrete
    linear model at ``positions`` [n, 2], on the packing's :func:`hessian`. Read-only (kept)."""
    phase = m.phase if m.phase is not None else model.phase
    # the operator's inputs: a run's length (steps, discard) is not one, so the windows and
    # halves of a run (granwork.adaptive) read what its analysis solved
    scheme = (model.damping_scheme, model.timestep(m.lattice), effective_mass(model, m.lattice)) if discrete else None
    key = (("u", tuple(float(w) for w in omegas), scheme, model.mass, model.damping, model.amplitude, phase,
            m.source_index, m.input1, m.input2) + _hessian_key(m, model, positions))

    def make():
        hess = hessian(m, model, positions)
        out = []
        for w in omegas:
            mass, damping = mass_and_damping(model, m, w) if discrete else (model.mass, model.damping)
            out.append(linear.steady_state_cases(hess, mass, damping, [w], m.source_index, m.input1, m.input2,
                                                 model.amplitude, phase)[0])
        return np.array(out)
    return _kept(key, make)


def correction(m: Material, model: Model, positions: np.ndarray, omegas, tracked: list[int]) -> dict:
    """{omega: [4, k]} to add to MD gains: linear continuous minus linear discrete gains."""
    cont = responses(m, model, positions, omegas, False)
    disc = responses(m, model, positions, omegas, True)
    a = model.amplitude
    denom = np.array([a + a * int(c[0]) + a * int(c[1]) for c in CASES])[:, None]
    return {w: (np.abs(cont[j][:, tracked, 0]) - np.abs(disc[j][:, tracked, 0])) / denom
            for j, w in enumerate(omegas)}


def initial_states(m: Material, model: Model, positions: np.ndarray, scene: Scene) -> np.ndarray:
    """Per copy of ``scene``: displacement and velocity ``[len(scene), n, 4]`` (dx, dy, vx, vy)
    of the linear steady state at t = 0, the start of a warm-started MD run.

    For the fix viscous schemes the start is the steady state of the discrete recurrence, with
    v^0 chosen so that LAMMPS's first step lands on x^1 = Im(u z) exactly; then the linearised
    run is periodic from step 0. For the published scheme it is the continuous steady state
    (x = Im u, v = omega Re u). A copy driven at several frequencies starts on the sum of their
    steady states (superposition); noise on a port starts from rest.
    """
    lat = m.lattice
    pos = np.asarray(positions, dtype=float)
    H = hessian(m, model, pos)
    omegas = scene_omegas(scene)
    exact = model.damping_scheme in SCHEMES
    u = responses(m, model, pos, omegas, exact)  # [n_omega, 4, n, 2]
    out = np.zeros((len(scene), m.n, 4))
    dt = model.timestep(lat)
    mp = effective_mass(model, lat)
    for c, item in enumerate(scene):
        for w in drive_omegas(item):
            uc = u[omegas.index(w), CASES.index(item[0])]
            x0 = uc.imag
            out[c, :, :2] += x0
            if exact:
                # x^1 = x^0 + dt v^0 + dt^2/(2 m') (F(x^0) - B v^0), F linearised about the relaxed state
                x1 = (uc * complex(math.cos(w * dt), math.sin(w * dt))).imag
                f0 = -(H @ x0.ravel()).reshape(m.n, 2)
                out[c, :, 2:] += (x1 - x0 - dt * dt / (2 * mp) * f0) / (dt * (1 - dt * model.damping / (2 * mp)))
            else:
                out[c, :, 2:] += w * uc.real
    return out
