"""A material's nonlinear periodic steady state (``granwork.linear.harmonic``) for its model:
gains of the continuous model, and the MD start on the discrete orbit.

The MD warm start of ``granwork.linear.discrete`` puts every free disk on the *linear* steady
state; where contacts open the true (nonlinear) periodic state is far from it and the transient
left after the settle dominates the error, some materials approaching their orbit at a tenth of
the linearised decay rate. Starting on the harmonic-balance orbit of the discretised recurrence
leaves only the truncation of the harmonic series and the orbit's round-off to decay.
"""
from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from granwork.linear import discrete, floquet, harmonic, packing as linear
from granwork.system.contact import law as contact_law
from granwork.system.drive import CASES, Scene, extras, port_amplitudes, port_phases
from granwork.system.material import Material
from granwork.system.model import Model, effective_mass

# harmonics of the MD start (and of its gains' correction). What the start leaves of the truncation
# decays in the settle, and 4 gave the same MD gains as 8 on the first held-out materials; not on
# fresher ones (rng seed 5012 of the accuracy study: worst 2.1e-3 at 4, 9.8e-4 at 8), whose
# orbits near a fold of the response decay slowly (docs/history/accuracy.md). 8 costs about 12% more CPU
# per opening material.
START_HARMONICS = 8

# "opening": a copy whose linear response opens a contact at this fraction of the drive amplitude
OPENING_THRESHOLD = 0.5  # measured on the tuning materials: 0.75 leaves 2.1e-3 there, 0.5 4.0e-4 (docs/history/accuracy.md)


def _packing(m: Material) -> tuple:
    """(k, diameter, lx, ly, ports): a material's packing as ``granwork.linear.harmonic`` takes it."""
    lat = m.lattice
    return m.k, lat.diameter, lat.lx, lat.ly, [m.source_index, m.input1, m.input2]


def _phases(m: Material, model: Model) -> np.ndarray:
    return port_phases(m.phase if m.phase is not None else model.phase)


def _law(model: Model) -> tuple:
    """(mixing, contact): the contact law's arguments of ``granwork.linear.harmonic``."""
    return model.mixing, contact_law(model)


def _c(m: Material, model: Model, omega: float, H: int, exact: bool) -> np.ndarray:
    if exact:
        dt = model.timestep(m.lattice)
        return harmonic.discrete_c(omega, H, effective_mass(model, m.lattice), model.damping, dt)
    return harmonic.continuous_c(omega, H, model.mass, model.damping)


def case_orbit(m: Material, model: Model, positions: np.ndarray, case: str, omega: float,
               harmonics: int = harmonic.HARMONICS, exact: bool = False, samples: int | None = None):
    """The :class:`harmonic.Orbit` of input case ``case`` at ``omega``; ``exact``: of the discretised
    recurrence the MD integrates (fix viscous schemes only), else of the continuous model."""
    return cases_orbits(m, model, positions, [case], omega, harmonics, exact, samples)[0]


_CACHE: OrderedDict = OrderedDict()  # the last orbits solved: the MD start's are its correction's
_CACHE_SIZE = 64


def cases_orbits(m: Material, model: Model, positions: np.ndarray, cases, omega: float,
                 harmonics: int = harmonic.HARMONICS, exact: bool = False, samples: int | None = None,
                 starts: dict | None = None):
    """:func:`case_orbit` of several input cases at one omega: :func:`items_orbits` of
    ``(case, omega)``; ``starts``: {case: X or Orbit}."""
    items = [(c, float(omega)) for c in cases]
    st = None if starts is None else {(c, float(omega)): v for c, v in starts.items()}
    return items_orbits(m, model, positions, items, harmonics, exact, samples, st)


def _key(m: Material, model: Model, pos: np.ndarray, omega: float, harmonics: int, exact: bool,
         samples: int | None, how: str = "newton") -> tuple:
    lat = m.lattice
    phase = m.phase if m.phase is not None else model.phase
    return (m.stiffness, m.source_index, m.input1, m.input2, model.mixing, contact_law(model), model.amplitude,
            phase, model.mass, model.damping, float(omega), harmonics, samples,
            (model.timestep(lat), model.damping_scheme) if exact else None, pos.tobytes(), how)


_STEP = 13  # the (dt, scheme) slot of a _key


def _other_step(key: tuple) -> harmonic.Orbit | None:
    """The newest kept orbit of the drive of ``key`` (a discrete one's) at another time step."""
    for k in reversed(_CACHE):
        if (len(k) == len(key) and k[-1] == key[-1] and k[_STEP] is not None and k[_STEP] != key[_STEP]
                and k[:_STEP] == key[:_STEP] and k[_STEP + 1:] == key[_STEP + 1:]):
            return _CACHE[k]
    return None


def _keep(key: tuple, o: harmonic.Orbit) -> None:
    _CACHE[key] = o
    if len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)


def items_orbits(m: Material, model: Model, positions: np.ndarray, items, harmonics: int = harmonic.HARMONICS,
                 exact: bool = False, samples: int | None = None, starts: dict | None = None,
                 stability: bool = False):
    """The orbits of several ``(case, omega)`` items, those of one omega solved together, each
    kept for the next call with the same material, model, packing and drive. ``starts``: {item:
    X or Orbit} to start Newton from (the other operator's orbit: they differ by the time-step
    error only). A discrete orbit keeps its forces and tangent (for :func:`continuous_step`)
    until that step has used them, a continuous one does not keep them.

    ``stability``: the orbit an MD start would use (:func:`_checked`: its ``multiplier``, and
    past a period doubling the period-2 orbit), kept apart from the orbit Newton found, so what a
    call returns never depends on which calls came before it. A kept orbit without its tangent
    is solved again from itself to be checked."""
    pos = np.ascontiguousarray(positions, float)
    items = [(c, float(w)) for c, w in items]
    keys = {it: _key(m, model, pos, it[1], harmonics, exact, samples) + (it[0],) for it in items}
    checked = {it: k + ("checked",) for it, k in keys.items()}
    out = {it: _CACHE[(checked if stability else keys)[it]] for it in items
           if (checked if stability else keys)[it] in _CACHE}
    starts = dict(starts or {})
    for it in items:
        o = _CACHE.get(keys[it]) if it not in out else None
        if stability and o is not None:
            if not o.converged or o.tangent is not None:
                out[it] = _checked(m, model, pos, o, exact)
                _keep(checked[it], out[it])
            else:
                starts[it] = o.coefficients
    todo = [it for it in dict.fromkeys(items) if it not in out]
    if exact:  # a second run at a finer step (granwork.adaptive): from the orbit at the other step
        for it in list(todo):
            other = _other_step(keys[it]) if it not in starts else None
            if other is None:
                continue
            if other.converged:
                starts[it] = other.coefficients
            else:  # every restart failed there; the operators differ by the time-step error only
                out[it] = other
                todo.remove(it)
    # one Newton per omega (measured: one for both was slower with one GMRES for all cases, and
    # no faster since each case has its own Krylov space, harmonic.gmres_cases)
    for todo in [[it for it in todo if it[1] == w] for w in dict.fromkeys(w for _, w in todo)]:
        if not todo:
            continue
        amps = np.array([port_amplitudes(c, model.amplitude) for c, _ in todo])
        omegas = np.array([w for _, w in todo])
        cs = np.array([_c(m, model, w, harmonics, exact) for w in omegas])
        solved = harmonic.solve_cases(pos, *_packing(m), amps, _phases(m, model), omegas, cs, *_law(model), samples,
                                      starts=[starts.get(it) for it in todo] if starts else None)
        for it, o in zip(todo, solved):
            use = o
            if stability:
                use = _checked(m, model, pos, o, exact)
                _keep(checked[it], use)
            if not exact:
                for x in (o, use):
                    x.forces = x.tangent = None  # nothing starts from a continuous orbit's state
            out[it] = use
            _keep(keys[it], o)
    return [out[it] for it in items]


def _checked(m: Material, model: Model, pos: np.ndarray, o: harmonic.Orbit, exact: bool) -> harmonic.Orbit:
    """The orbit an MD copy would start on in place of ``o`` (converged, with its tangent): ``o``
    with its ``multiplier`` set, or where o is unstable (:func:`unstable`) the stable period-2
    orbit past its doubling (:func:`_doubled`) if there is one. Not converged: ``o``."""
    if not o.converged:
        return o
    try:
        o.multiplier = _confirmed_multiplier(m, model, pos, o, exact)
    except ValueError:  # a non-finite tangent: nothing to start an MD run on
        o.multiplier = math.inf
        return o
    return (_doubled(m, model, pos, o, exact) or o) if unstable(o) else o


def _confirmed_multiplier(m: Material, model: Model, pos: np.ndarray, o: harmonic.Orbit, exact: bool) -> float:
    """The orbit's :func:`multiplier`, and where that is within its error of 1 or above
    (``floquet.MULTIPLIER_ERROR``) the multiplier of a finer tangent (CONFIRM_SAMPLES a period) in
    its place: the orbit's own samples can miss a contact's switch (:func:`unstable`)."""
    mu = multiplier(o, model, _mass(m, model, exact))
    if not mu <= 1.0 - floquet.MULTIPLIER_ERROR:
        fine = harmonic.tangent_samples(pos, *_packing(m), _phases(m, model), o, CONFIRM_SAMPLES * o.period,
                                        *_law(model))
        mu = floquet.largest_multiplier(fine, o.omega, _mass(m, model, exact), model.damping)
    return mu


def _mass(m: Material, model: Model, exact: bool) -> float:
    """The mass of the equation an orbit solves: the discrete recurrence's effective mass
    (m + B dt / 2 under ``second-order``) for a discrete orbit."""
    return effective_mass(model, m.lattice) if exact else model.mass


def multiplier(o: harmonic.Orbit, model: Model, mass: float | None = None) -> float:
    """max |Floquet multiplier| of a converged orbit from its tangent samples (from above:
    ``floquet.largest_multiplier`` of mass y'' + B y' + K(t) y = 0, ``mass`` the model's unless
    given: the continuous limit of the recurrence the MD integrates). The tangent an orbit keeps
    may be of Newton's last iterate but one (``harmonic.Orbit``): on the accuracy study's orbits
    the same to 5 digits."""
    return floquet.largest_multiplier(o.tangent, o.omega, model.mass if mass is None else mass, model.damping)


# samples a period of the tangent that confirms an orbit found unstable on its own 64: a random
# material at amplitude 1e-2 (bench.speed.random_materials, rng 5; omega 10, case 10) had 1.23
# there and 0.90, 0.897, 0.896, 0.894 at 128, 256, 512, 1024 (held4 #3's flip: 1.075 / 1.067)
CONFIRM_SAMPLES = 256
# the error of a multiplier on CONFIRM_SAMPLES (held4 #3's flip: 1.075 at 256, 1.067 at 1024; the
# bound's own overstatement 0.7%, floquet.SQUARINGS). An orbit above 1 + this there is unstable:
# fold9012 #8 at omega 20, case 11, a restart's orbit of 1.016 on its own samples and 1.014 at 512
# and 2048, from which the packing drifts (no periodic state after 80 time units; its start was
# 2.1e-2 off the truth, unflagged), where the orbits of every other fold case were 0.87-0.97
CONFIRMED_ERROR = 0.01
DOUBLING_HARMONICS = 2  # the period-2 orbit's harmonics of omega / 2 per harmonic of the start's orbit


def _doubled(m: Material, model: Model, pos: np.ndarray, o: harmonic.Orbit, exact: bool):
    """The stable orbit of period 2T past the period doubling of the unstable orbit ``o``
    (``harmonic.period_doubled``, its ``multiplier`` over 2T), or None: where o's leading
    multiplier is not real and negative (an instability other than a flip), or no stable
    period-2 orbit is found. On held4 #3 at omega 20, case 11 (o's multiplier -1.07) the period-2
    orbit's gain is 1.2e-3 from the truth, o's 2.7e-2 (docs/history/accuracy.md)."""
    mu, mode = floquet.leading_mode(o.tangent, o.omega, _mass(m, model, exact), model.damping)
    if not (mu.real < 0 and floquet.is_real(mu)):
        return None
    c2 = _c(m, model, o.omega / 2, DOUBLING_HARMONICS * o.harmonics, exact)
    d = harmonic.period_doubled(pos, *_packing(m), _phases(m, model), o, c2, mode, *_law(model))
    if d is None:
        return None
    d.restarted = o.restarted
    try:
        d.multiplier = _confirmed_multiplier(m, model, pos, d, exact)
    except ValueError:  # a non-finite tangent (as in _checked): no start
        return None
    return None if unstable(d) else d


def unstable(o: harmonic.Orbit) -> bool:
    """Whether the orbit is unstable beyond its multiplier's measured error (CONFIRMED_ERROR: a
    multiplier near 1 or above is one of the finer tangent, :func:`_confirmed_multiplier`); False
    where not checked."""
    return o.multiplier is not None and not o.multiplier <= 1.0 + CONFIRMED_ERROR  # nan: unstable


def continuous_step(m: Material, model: Model, positions: np.ndarray, items, discrete_orbits,
                    harmonics: int) -> list:
    """The continuous model's orbits of ``items`` from their converged discrete orbits by one
    Newton step, accepted at a residual <= 1e-6, else Newton on to convergence
    (``harmonic.step_cases``; the correction's continuous orbit: the gains move by <= 3e-6 of
    themselves against Newton's, docs/history/accuracy.md), cached apart from the Newton-converged ones.
    The discrete orbits' stored state is dropped once used (a later step without it evaluates
    the same state again, to the same bits)."""
    pos = np.ascontiguousarray(positions, float)
    items = [(c, float(w)) for c, w in items]
    keys = {it: _key(m, model, pos, it[1], harmonics, False, None, "step" if od.period == 1 else "step2") + (it[0],)
            for it, od in zip(items, discrete_orbits)}
    out = {it: _CACHE[keys[it]] for it in items if keys[it] in _CACHE}
    todo_all = [(it, o) for it, o in zip(items, discrete_orbits) if it not in out]
    # one step per omega and number of harmonics (a period-doubled orbit: half the omega, twice the harmonics)
    for g in dict.fromkeys((o.omega, o.coefficients.shape[0]) for _, o in todo_all):
        todo = [(it, o) for it, o in todo_all if (o.omega, o.coefficients.shape[0]) == g]
        omegas = np.array([o.omega for _, o in todo])
        cs = np.array([_c(m, model, o.omega, o.harmonics, False) for _, o in todo])
        stepped = harmonic.step_cases(pos, *_packing(m), _phases(m, model), omegas, cs, [o for _, o in todo],
                                      *_law(model))
        for (it, od), o in zip(todo, stepped):
            od.forces = od.tangent = None
            o.period = od.period
            out[it] = o
            _keep(keys[it], o)
    return [out[it] for it in items]


def on_orbit(m: Material, model: Model, positions: np.ndarray, scene: Scene, where: str) -> list[bool]:
    """Per copy of ``scene``: whether the model asks for it to start on the orbit (``where``:
    "always", "opening": its linear response opens a contact, "off"); plain copies only."""
    if where == "off":
        return [False] * len(scene)
    ratio = opening_ratios(m, model, positions, scene) if where == "opening" else None
    return [not any(extras(item)) and (ratio is None or ratio[r] >= OPENING_THRESHOLD) for r, item in enumerate(scene)]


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
                   harmonics: int | None = None, orbit_positions: np.ndarray | None = None
                   ) -> tuple[np.ndarray, list[str]]:
    """(states ``[len(scene), n, 4]`` (dx, dy, vx, vy) at t = 0, per copy how it starts):
    ``discrete.initial_states`` at ``positions``, with every copy :func:`on_orbit` asks for put on
    the harmonic-balance orbit of the discrete recurrence instead of the linear steady state.
    v^0 is chosen, as there, so that the first velocity-Verlet step lands on the orbit's x^1, here
    with the nonlinear force at x^0. With ``where`` "opening" a scene in the linear regime gets
    exactly ``discrete.initial_states``. Per copy: "orbit", "orbit (restarted)"
    (``harmonic.Orbit.restarted``: Newton from the linear start failed, past a fold of the
    response or a drive that opens most contacts, and a restart found the orbit), "linear" (not
    asked for), "linear (harmonic balance did not converge)": a copy whose Newton fails keeps the
    linear start and says so, "orbit (period
    doubled)": the orbit was unstable through a real negative multiplier and the copy starts on the
    stable orbit of period 2T past that doubling (:func:`_doubled`; "orbit (restarted, period
    doubled)" where that orbit was a restart's), or "linear (orbit unstable)":
    the orbit's largest Floquet multiplier is above 1 (:func:`unstable`) and no such orbit was
    found, the MD would leave it (held-out material held4 #3 at omega 20, case 11: after about 16
    time units, docs/history/accuracy.md), and the copy keeps the linear start. ``orbit_positions``: the packing to solve the orbits on (default ``positions``; the
    MD engine passes its unwrapped copy, so its orbits are those its gains' correction uses)."""
    harmonics = START_HARMONICS if harmonics is None else harmonics
    pos = np.asarray(positions, float)
    opos = pos if orbit_positions is None else np.asarray(orbit_positions, float)
    states = discrete.initial_states(m, model, pos, scene)
    exact = model.damping_scheme in discrete.SCHEMES
    lat = m.lattice
    dt = model.timestep(lat)
    mp = effective_mass(model, lat)
    n = m.n
    want = [r for r, ok in enumerate(on_orbit(m, model, opos, scene, where)) if ok]
    orbits = dict(zip(want, items_orbits(m, model, opos, [(scene[r][0], float(scene[r][1])) for r in want],
                                         harmonics, exact, stability=True)))
    on = []
    for r, item in enumerate(scene):
        if r not in orbits:
            on.append("linear")
            continue
        o = orbits[r]
        if not o.converged:
            on.append("linear (harmonic balance did not converge)")
            continue
        if unstable(o):
            on.append("linear (orbit unstable)")
            continue
        x0, x1 = o.displacement([0.0, dt], n)
        if exact:
            q = opos.ravel() + x0
            f0 = linear.energy_and_forces(q.reshape(n, 2), m.k, lat.diameter, lat.lx, lat.ly, model.mixing,
                                          contact_law(model))[1].ravel()
            v0 = (x1 - x0 - dt * dt / (2 * mp) * f0) / (dt * (1 - dt * model.damping / (2 * mp)))
        else:
            v0 = _velocity(o, n)
        states[r, :, :2] = x0.reshape(n, 2)
        states[r, :, 2:] = v0.reshape(n, 2)
        notes = [note for note, yes in (("restarted", o.restarted), ("period doubled", o.period == 2))
                 if yes]
        on.append(f"orbit ({', '.join(notes)})" if notes else "orbit")
    return states, on


def correction(m: Material, model: Model, positions: np.ndarray, omegas, tracked: list[int],
               harmonics: int | None = None, items=None) -> tuple[dict, dict, dict, dict]:
    """({omega: [4, k]} to add to MD gains, {omega: [4] bool: the case's correction is the
    orbit's}, {omega: [4, k] gains of the discrete orbits (nan where not used)}, {omega: [4, k]
    the linear correction}): ``discrete.correction`` (G_linear - G_linear,discrete), with every case that
    starts on its orbit (the rule of :func:`initial_states`, both orbits converged) corrected by
    the nonlinear G_orbit - G_orbit,discrete instead: where contacts open the time-step error is
    mostly nonlinear, and the MD run, started on the discrete orbit, shows that orbit's gain. A
    case whose discrete orbit is unstable (:func:`unstable`) started on the linear state and gets
    the linear correction. ``items``: the (case, omega) pairs a run drove, where not all (a re-run
    of some cases, ``granwork.adaptive.measure``): the others get the linear correction, with no
    orbit solved at this model for them."""
    harmonics = START_HARMONICS if harmonics is None else harmonics
    driven = None if items is None else {(c, float(w)) for c, w in items}
    lin = discrete.correction(m, model, positions, omegas, tracked)
    out = {w: v.copy() for w, v in lin.items()}
    used, gd = {}, {}
    ports = {m.source_index, m.input1, m.input2}
    want = {}
    for w in omegas:
        w = float(w)
        scene = tuple((c, w) for c in CASES)
        want[w] = [c for c, ok in zip(CASES, on_orbit(m, model, positions, scene, model.orbit_start))
                   if ok and (driven is None or (c, w) in driven)]
        used[w] = np.zeros(len(CASES), bool)
        gd[w] = np.full((len(CASES), len(tracked)), np.nan)
    items = [(c, w) for w, cs in want.items() for c in cs]
    if items:
        exact = model.damping_scheme in discrete.SCHEMES
        disc = items_orbits(m, model, positions, items, harmonics, exact, stability=True)
        ok = [(it, od) for it, od in zip(items, disc) if od.converged and not unstable(od)]
        if exact:
            cont = continuous_step(m, model, positions, [it for it, _ in ok], [od for _, od in ok], harmonics)
        else:  # the start's orbit is the continuous one: its time-step correction is nil
            cont = [od for _, od in ok]
        for ((c, w), od), oc in zip(ok, cont):
            if not oc.converged:
                continue
            i = CASES.index(c)
            denom = port_amplitudes(c, model.amplitude).sum()
            for j, p in enumerate(tracked):
                if p in ports:
                    continue
                col = int(np.flatnonzero(oc.free == 2 * p)[0])
                out[w][i, j] = (abs(oc.at_drive()[col]) - abs(od.at_drive()[col])) / denom
                gd[w][i, j] = abs(od.at_drive()[col]) / denom
            used[w][i] = True
    return out, used, gd, lin


_RATIOS: OrderedDict = OrderedDict()  # {key of material, model, packing, omega: [4] per case}: on_orbit
# asks for the same ratios at the start and at each correction (3-5 times an evaluation)


def opening_ratios(m: Material, model: Model, positions: np.ndarray, scene: Scene) -> np.ndarray:
    """Per copy of ``scene``: drive amplitude over the one at which its linear (continuous)
    response first opens a contact, ``[len(scene)]`` (>= 1: a contact opens)."""
    lat = m.lattice
    pos = np.ascontiguousarray(positions, float)
    phase = m.phase if m.phase is not None else model.phase
    base = (m.stiffness, m.source_index, m.input1, m.input2, phase, model.mixing, contact_law(model), model.mass,
            model.damping, model.amplitude, lat.diameter, lat.lx, lat.ly, pos.tobytes())
    omegas = sorted({float(item[1]) for item in scene})
    todo = [w for w in omegas if base + (w,) not in _RATIOS]
    if todo:
        u = discrete.responses(m, model, pos, todo, False)  # [n_omega, 4, n, 2]
        a = model.amplitude
        # the contacts once, every case of every omega in one call (the same numbers as one by one)
        at = linear.contacts(pos, lat.diameter, lat.lx, lat.ly), linear._wall_contacts(pos, lat.diameter, lat.ly)
        opens = linear.opening_amplitude(pos, lat.diameter, lat.lx, lat.ly, u, a, contacts_at=at)  # [n_omega, 4]
        for j, w in enumerate(todo):
            _RATIOS[base + (w,)] = a / opens[j]
            if len(_RATIOS) > _CACHE_SIZE:
                _RATIOS.popitem(last=False)
    return np.array([_RATIOS[base + (float(item[1]),)][CASES.index(item[0])] for item in scene])


def _velocity(o: harmonic.Orbit, n: int) -> np.ndarray:
    """dx/dt ``[2n]`` of the orbit at t = 0 (free DOFs; the ports are left to the drive)."""
    H = o.harmonics
    v = np.zeros(2 * n)
    for h in range(1, H + 1):
        v[o.free] += h * o.omega * o.coefficients[2 * h]  # d/dt b sin(h w t) at 0
    return v
