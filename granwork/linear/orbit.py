"""A material's nonlinear periodic steady state (``granwork.linear.harmonic``) for its model:
gains of the continuous model, and the MD start on the discrete orbit.

The MD warm start of ``granwork.linear.discrete`` puts every free disk on the *linear* steady
state; where contacts open the true (nonlinear) periodic state is far from it and the transient
left after the settle dominates the error, some materials approaching their orbit at a tenth of
the linearised decay rate. Starting on the harmonic-balance orbit of the discretised recurrence
leaves only the truncation of the harmonic series and the orbit's round-off to decay.
"""
from __future__ import annotations

import numpy as np

from granwork.linear import discrete, harmonic, packing as linear
from granwork.system.contact import law as contact_law
from granwork.system.drive import CASES, Scene, extras, port_amplitudes, port_phases
from granwork.system.material import Material
from granwork.system.model import Model, effective_mass


def _c(m: Material, model: Model, omega: float, H: int, exact: bool) -> np.ndarray:
    if exact:
        dt = model.timestep(m.lattice)
        return harmonic.discrete_c(omega, H, effective_mass(model, m.lattice), model.damping, dt)
    return harmonic.continuous_c(omega, H, model.mass, model.damping)


def case_orbit(m: Material, model: Model, positions: np.ndarray, case: str, omega: float,
               harmonics: int = harmonic.HARMONICS, exact: bool = False, samples: int | None = None):
    """The :class:`harmonic.Orbit` of input case ``case`` at ``omega``; ``exact``: of the discretised
    recurrence the MD integrates (fix viscous schemes only), else of the continuous model."""
    lat = m.lattice
    phase = m.phase if m.phase is not None else model.phase
    return harmonic.solve(positions, m.k, lat.diameter, lat.lx, lat.ly, [m.source_index, m.input1, m.input2],
                          port_amplitudes(case, model.amplitude), port_phases(phase), omega,
                          _c(m, model, omega, harmonics, exact), model.mixing, contact_law(model), samples)


def cases_orbits(m: Material, model: Model, positions: np.ndarray, cases, omega: float,
                 harmonics: int = harmonic.HARMONICS, exact: bool = False, samples: int | None = None):
    """:func:`case_orbit` of several input cases at one omega, solved together."""
    lat = m.lattice
    phase = m.phase if m.phase is not None else model.phase
    amps = np.array([port_amplitudes(c, model.amplitude) for c in cases])
    return harmonic.solve_cases(positions, m.k, lat.diameter, lat.lx, lat.ly, [m.source_index, m.input1, m.input2],
                                amps, port_phases(phase), omega, _c(m, model, omega, harmonics, exact), model.mixing,
                                contact_law(model), samples)


def gains(m: Material, model: Model, positions: np.ndarray, omegas, harmonics: int = harmonic.HARMONICS,
          samples: int | None = None) -> tuple[dict[float, np.ndarray], bool]:
    """(gains ``{omega: [4]}`` of the output from the continuous model's orbits, all converged)."""
    out, ok = {}, True
    for w in omegas:
        orbs = cases_orbits(m, model, positions, CASES, float(w), harmonics, False, samples)
        ok &= all(o.converged for o in orbs)
        out[float(w)] = harmonic.orbit_gains(orbs, m.output_index, orbs[0].free, model.amplitude, CASES)
    return out, ok


def initial_states(m: Material, model: Model, positions: np.ndarray, scene: Scene, where: str = "always",
                   harmonics: int = harmonic.HARMONICS) -> tuple[np.ndarray, list[str]]:
    """(states ``[len(scene), n, 4]`` (dx, dy, vx, vy) at t = 0, per copy whether it is on the
    orbit): ``discrete.initial_states`` with every plain copy whose orbit converged put on the
    harmonic-balance orbit of the discrete recurrence instead of the linear steady state. v^0 is
    chosen, as there, so that the first velocity-Verlet step lands on the orbit's x^1, here with
    the nonlinear force at x^0. ``where``: "always", or "opening": only the copies whose linear
    response opens a contact (``packing.opening_amplitude`` below the drive amplitude), so a scene
    in the linear regime gets exactly ``discrete.initial_states``. Per copy: "orbit", "linear"
    (not asked for: no predicted opening, extra frequencies or noise) or "linear (harmonic balance
    did not converge)": a copy whose Newton fails keeps the linear start and says so."""
    pos = np.asarray(positions, float)
    states = discrete.initial_states(m, model, pos, scene)
    exact = model.damping_scheme in discrete.SCHEMES
    lat = m.lattice
    dt = model.timestep(lat)
    mp = effective_mass(model, lat)
    n = m.n
    ratio = opening_ratios(m, model, pos, scene) if where == "opening" else None
    want = [r for r, item in enumerate(scene)
            if not any(extras(item)) and (ratio is None or ratio[r] >= 1.0)]
    orbits = {}
    for w in sorted({float(scene[r][1]) for r in want}):
        rows = [r for r in want if float(scene[r][1]) == w]
        orbits.update(zip(rows, cases_orbits(m, model, pos, [scene[r][0] for r in rows], w, harmonics, exact)))
    on = []
    for r, item in enumerate(scene):
        if r not in orbits:
            on.append("linear")
            continue
        o = orbits[r]
        if not o.converged:
            on.append("linear (harmonic balance did not converge)")
            continue
        x0, x1 = o.displacement([0.0, dt], n)
        if exact:
            q = pos.ravel() + x0
            f0 = linear.energy_and_forces(q.reshape(n, 2), m.k, lat.diameter, lat.lx, lat.ly, model.mixing,
                                          contact_law(model))[1].ravel()
            v0 = (x1 - x0 - dt * dt / (2 * mp) * f0) / (dt * (1 - dt * model.damping / (2 * mp)))
        else:
            v0 = _velocity(o, n)
        states[r, :, :2] = x0.reshape(n, 2)
        states[r, :, 2:] = v0.reshape(n, 2)
        on.append("orbit")
    return states, on


def opening_ratios(m: Material, model: Model, positions: np.ndarray, scene: Scene) -> np.ndarray:
    """Per copy of ``scene``: drive amplitude over the one at which its linear (continuous)
    response first opens a contact, ``[len(scene)]`` (>= 1: a contact opens)."""
    lat = m.lattice
    omegas = sorted({float(item[1]) for item in scene})
    u = discrete.responses(m, model, positions, omegas, False)  # [n_omega, 4, n, 2]
    a = model.amplitude
    out = np.empty(len(scene))
    for r, item in enumerate(scene):
        uc = u[omegas.index(float(item[1])), CASES.index(item[0])]
        out[r] = a / float(linear.opening_amplitude(positions, lat.diameter, lat.lx, lat.ly, uc, a))
    return out


def _velocity(o: harmonic.Orbit, n: int) -> np.ndarray:
    """dx/dt ``[2n]`` of the orbit at t = 0 (free DOFs; the ports are left to the drive)."""
    H = (o.coefficients.shape[0] - 1) // 2
    v = np.zeros(2 * n)
    for h in range(1, H + 1):
        v[o.free] += h * o.omega * o.coefficients[2 * h]  # d/dt b sin(h w t) at 0
    return v
