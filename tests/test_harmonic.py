"""Harmonic balance (granwork.linear.harmonic, granwork.linear.orbit): the nonlinear periodic orbit."""
from collections import OrderedDict
from dataclasses import replace

import numpy as np
import pytest

from granwork.linear import discrete, floquet, harmonic, orbit, packing as linear
from granwork.linear.engine import LinearEngine
from granwork.system.contact import law as contact_law
from granwork.system.drive import CASES, full_scene, port_amplitudes, port_phases
from granwork.system.material import from_dict
from granwork.system.model import model_for

from conftest import reference


def _relaxed(m, model):
    return LinearEngine().relax(m, model).relaxed


def _truth_case(name):
    """(data, material, accurate model, relaxed packing) of the truth file tests/data/``name``."""
    data = reference(name)
    m = from_dict(data["material"])
    model = model_for("accurate")
    return data, m, model, _relaxed(m, model)


def _random_material():
    rng = np.random.default_rng(5)
    return from_dict({"stiffness": np.round(rng.uniform(1, 10, 30), 1).tolist(), "input1": 8, "input2": 20})


@pytest.mark.parametrize("which", ["published", "random", "lj"])
def test_tiny_drive_reproduces_the_linear_engine(best_seed1, which):
    # at A = 1e-6 no contact opens and the geometric nonlinearity is ~1e-6 of the response: the
    # orbit's fundamental must be the linear engine's steady state, continuous and discrete alike
    # (lj: the general force path, one sample at a time)
    m = from_dict(best_seed1) if which != "random" else _random_material()
    model = model_for("accurate", amplitude=1e-6, contact="lj" if which == "lj" else "harmonic")
    pos = _relaxed(m, model)
    g, ok = orbit.gains(m, model, pos, [10.0, 20.0], harmonics=4)
    assert ok
    lin = linear.linear_gains(pos, m.k, m.lattice.diameter, m.lattice.lx, m.lattice.ly, m.source_index, m.input1,
                              m.input2, m.output_index, [10.0, 20.0], 1e-6, mixing=model.mixing,
                              contact=contact_law(model))
    for j, w in enumerate((10.0, 20.0)):
        assert np.max(np.abs(g[w] - lin[j])) < 2e-6 * max(1.0, np.max(lin[j]))
    # the discrete orbit: the linear steady state of the recurrence (discrete.responses), every DOF
    u = discrete.responses(m, model, pos, [20.0], True)[0]
    for c, o in zip(CASES, orbit.cases_orbits(m, model, pos, CASES, 20.0, 4, exact=True)):
        z = o.harmonic(1)
        ref = u[CASES.index(c)].ravel()[o.free]
        assert np.max(np.abs(z - ref)) < 2e-6 * np.max(np.abs(ref))


def test_residual_is_converged_in_an_independent_evaluation():
    # the orbit's residual recomputed here with the general force code (packing.energy_and_forces,
    # one sample at a time), not the batched kernel the solver used
    m = _random_material()
    model = model_for("accurate", amplitude=2e-3)  # contacts open at this amplitude
    pos = _relaxed(m, model)
    lat = m.lattice
    H, N, w = 6, 48, 20.0
    c = harmonic.continuous_c(w, H, model.mass, model.damping)
    ports = [m.source_index, m.input1, m.input2]
    o = harmonic.solve(pos, m.k, lat.diameter, lat.lx, lat.ly, ports, port_amplitudes("11", model.amplitude),
                       port_phases(0.0), w, c, samples=N)
    assert o.converged and o.residual < 1e-10
    t = 2 * np.pi * np.arange(N) / (N * w)
    E = harmonic.basis(t, w, H)
    disp = o.displacement(t, m.n)
    disp[:, [2 * p for p in ports]] += E @ o.port_coefficients
    f = np.array([linear.energy_and_forces((pos.ravel() + d).reshape(m.n, 2), m.k, lat.diameter, lat.lx, lat.ly,
                                           model.mixing, contact_law(model))[1].ravel()[o.free] for d in disp])
    wts = np.full(2 * H + 1, 2.0 / N)
    wts[0] = 1.0 / N
    DX = harmonic.dynamic_operator(c) @ o.coefficients
    R = DX - (E * wts).T @ f
    assert np.abs(R).max() < 1e-9 * np.abs(DX).max()
    # contacts did open: the orbit is not the linear response
    lin = linear.steady_state(linear.hessian(pos, m.k, lat.diameter, lat.lx, lat.ly), 1.0, 1.0, w, ports,
                              port_amplitudes("11", model.amplitude) * np.exp(1j * port_phases(0.0)))
    assert np.max(np.abs(o.harmonic(1) - lin[o.free])) > 1e-2 * np.max(np.abs(lin))


def test_orbit_gains_against_converged_md_where_contacts_open():
    # tests/data/hb_opening_truth.json: a random material whose contacts open at omega 20 (linear
    # engine 25% off), with its converged-MD truth (README of tests/data)
    data = reference("hb_opening_truth.json")
    m = from_dict(data["material"])
    model = model_for("accurate")
    g, ok = orbit.gains(m, model, _relaxed(m, model), [10.0, 20.0])
    assert ok
    for w in ("10.0", "20.0"):
        t = np.array(data["truth"][w])
        assert np.max(np.abs(g[float(w)] - t) / np.maximum(t, 0.1)) < data["hb_tolerance"]


def test_start_falls_back_where_newton_does_not_converge(monkeypatch, best_seed1):
    m = from_dict(best_seed1)
    model = model_for("accurate", amplitude=3e-3)
    pos = _relaxed(m, model)
    scene = full_scene([20.0])
    real = harmonic.solve_cases

    def one_step(*args, **kw):
        kw["maxiter"] = 1
        return real(*args, **kw)
    monkeypatch.setattr(harmonic, "solve_cases", one_step)
    monkeypatch.setattr(harmonic, "PTC_STEPS", 0)  # nor the pseudo-transient rescue
    monkeypatch.setattr(orbit, "_CACHE", OrderedDict())  # (orbits of this setting only)
    states, on = orbit.initial_states(m, model, pos, scene, "always")
    assert on == ["linear (harmonic balance did not converge)"] * 4
    assert np.array_equal(states, discrete.initial_states(m, model, pos, scene))


def test_opening_start_is_the_linear_start_in_the_linear_regime(best_seed1):
    m = from_dict(best_seed1)
    model = model_for("accurate", orbit_start="opening")
    pos = _relaxed(m, model)
    scene = full_scene([10.0, 20.0])
    assert np.max(orbit.opening_ratios(m, model, pos, scene)) < 1.0
    states, on = orbit.initial_states(m, model, pos, scene, "opening")
    assert on == ["linear"] * 8
    assert np.array_equal(states, discrete.initial_states(m, model, pos, scene))
    # asked for everywhere, the orbit start differs from the linear one by the nonlinearity only
    states2, on2 = orbit.initial_states(m, model, pos, scene, "always")
    assert on2 == ["orbit"] * 8
    assert 0 < np.max(np.abs(states2 - states)[..., :2]) < 1e-2 * model.amplitude * 10


@pytest.mark.lammps
def test_md_started_on_the_orbit_against_converged_md():
    # the default fidelity on the opening material: the copies whose linear response comes near
    # opening start on their discrete orbit and get its time-step correction (docs/history/accuracy.md:
    # measured 3.9e-4 here; 2.0e-2 with the linear start)
    from granwork.evaluation import evaluate, make_engine
    data = reference("hb_opening_truth.json")
    m = from_dict(data["material"])
    ev = evaluate(m, model_for("accurate"), [10.0, 20.0], make_engine("lammps"))
    assert ev.ok
    for w in ("10.0", "20.0"):
        t = np.array(data["truth"][w])
        e = np.max(np.abs(ev.gains[float(w)] - t) / np.maximum(t, 0.1))
        assert e < 1e-3
        assert ev.error_estimate[float(w)] >= e  # the estimate bounds it here


@pytest.mark.lammps
def test_md_start_falls_back_and_says_so(monkeypatch):
    from granwork.adaptive import run_scene
    from granwork.evaluation import evaluate, make_engine
    m = from_dict(reference("hb_opening_truth.json")["material"])
    eng = make_engine("lammps")
    real = harmonic.solve_cases

    def one_step(*args, **kw):
        kw["maxiter"] = 1
        return real(*args, **kw)
    monkeypatch.setattr(harmonic, "solve_cases", one_step)
    monkeypatch.setattr(harmonic, "PTC_STEPS", 0)  # nor the pseudo-transient rescue
    monkeypatch.setattr(orbit, "_CACHE", OrderedDict())  # (orbits of this setting only)
    orbit._CACHE.clear()
    model = model_for("accurate", orbit_start="always")
    run = run_scene(eng, m, model, full_scene([20.0]))
    assert run.meta["orbit_start"] == ["linear (harmonic balance did not converge)"] * 4
    # every copy fell back: the gains are those of the linear start and correction, bit for bit,
    # and the evaluation says so (evaluate --json: "start")
    ev = evaluate(m, model, [20.0], eng)
    assert ev.start == {20.0: {c: "linear (harmonic balance did not converge)" for c in CASES}}
    ev0 = evaluate(m, model_for("accurate", orbit_start="off"), [20.0], eng)
    assert np.array_equal(ev.gains[20.0], ev0.gains[20.0])
    orbit._CACHE.clear()


@pytest.mark.lammps
def test_linear_regime_is_bit_identical_with_the_opening_start(best_seed1):
    from granwork.evaluation import evaluate, make_engine
    m = from_dict(best_seed1)
    eng = make_engine("lammps")
    a = evaluate(m, model_for("accurate"), [10.0], eng)
    b = evaluate(m, model_for("accurate", orbit_start="off"), [10.0], eng)
    assert np.array_equal(a.gains[10.0], b.gains[10.0]) and a.error_estimate == b.error_estimate


def test_harmonic_engine_against_converged_md():
    from granwork.evaluation import evaluate, make_engine
    data = reference("hb_opening_truth.json")
    m = from_dict(data["material"])
    ev = evaluate(m, model_for("accurate"), [10.0, 20.0], make_engine("harmonic"))
    assert ev.ok and ev.engine in (None, "harmonic")
    for w in ("10.0", "20.0"):
        t = np.array(data["truth"][w])
        assert np.max(np.abs(ev.gains[float(w)] - t) / np.maximum(t, 0.1)) < data["hb_tolerance"]


def test_harmonic_engine_refuses_simultaneous_drives(best_seed1):
    from granwork.evaluation import evaluate_simultaneous, make_engine
    ev = evaluate_simultaneous(from_dict(best_seed1), model_for("accurate"), [10.0, 20.0], make_engine("harmonic"))
    assert not ev.ok and "one frequency" in ev.reason


@pytest.mark.parametrize("name, how", [("hb_flip_truth.json", "through a period doubling"),
                                       ("hb_unstable_restart_truth.json", "(Floquet multiplier 1.01")])
def test_harmonic_engine_refuses_an_unstable_orbit(name, how, fresh_orbits):
    """held4 #3 (a flip) and fold9012 #8 (an orbit past a fold) at omega 20: case 11's periodic
    orbit is unstable, and its gain was reported 2.8e-2 and 2.1e-2 off the truth with estimates
    under 1e-3; the engine refuses the material instead, saying which case and why."""
    from granwork.evaluation import evaluate, make_engine
    m = from_dict(reference(name)["material"])
    ev = evaluate(m, model_for("accurate"), [20.0], make_engine("harmonic"))
    assert not ev.ok and f"case 11 at omega 20 is unstable {how}" in ev.reason
    assert len(ev.reason.splitlines()) == 1


def _opening_setup():
    data = reference("hb_opening_truth.json")
    m = from_dict(data["material"])
    model = model_for("accurate")
    pos = _relaxed(m, model)
    lat = m.lattice
    H, dt = 4, model.timestep(lat)
    from granwork.system.model import effective_mass
    cd = np.array([harmonic.discrete_c(w, H, effective_mass(model, lat), model.damping, dt) for w in (10.0, 20.0)])
    cc = np.array([harmonic.continuous_c(w, H, model.mass, model.damping) for w in (10.0, 20.0)])
    geo = (pos, m.k, lat.diameter, lat.lx, lat.ly, [m.source_index, m.input1, m.input2])
    amps = np.array([port_amplitudes(c, model.amplitude) for c in ("11", "11")])
    return geo, amps, port_phases(0.0), cd, cc


def test_cases_of_several_omegas_in_one_newton_are_the_separate_orbits():
    # per-case omega and operator: one Newton for both omegas gives each omega's own orbit
    geo, amps, ph, cd, _ = _opening_setup()
    both = harmonic.solve_cases(*geo, amps, ph, np.array([10.0, 20.0]), cd)
    for i, w in enumerate((10.0, 20.0)):
        alone = harmonic.solve_cases(*geo, amps[i:i + 1], ph, w, cd[i])[0]
        assert both[i].converged and alone.converged and both[i].omega == w
        assert np.max(np.abs(both[i].coefficients - alone.coefficients)) < 1e-9 * np.max(np.abs(alone.coefficients))


def test_step_to_the_continuous_operator_against_its_newton_orbit():
    # orbit.correction's continuous orbit: one Newton step from the discrete orbit (step_cases),
    # accepted at a residual <= 1e-6, against Newton to convergence; the change of the fundamental
    # (what the correction is) must agree to 1e-3 of itself (measured 5e-4 at worst on the study's
    # materials), and the step from a start without its stored state (evaluated again at its
    # coefficients) agrees with the stored one's (Newton's last step evaluated the forces alone, so
    # the stored tangent is of the iterate before: a second-order difference, measured 1.4e-8 of
    # the step here)
    geo, amps, ph, cd, cc = _opening_setup()
    disc = harmonic.solve_cases(*geo, amps, ph, np.array([10.0, 20.0]), cd)
    assert all(o.converged and o.tangent is not None for o in disc)
    step = harmonic.step_cases(*geo, ph, np.array([10.0, 20.0]), cc, disc)
    newton = harmonic.solve_cases(*geo, amps, ph, np.array([10.0, 20.0]), cc, starts=disc)
    for od, os_, on in zip(disc, step, newton):
        assert on.converged and os_.converged and on.iterations >= 1 and os_.residual <= 1e-6
        change = np.abs(on.harmonic(1)) - np.abs(od.harmonic(1))
        err = np.abs(np.abs(os_.harmonic(1)) - np.abs(on.harmonic(1)))
        assert np.max(np.abs(change)) > 1e-4 * np.max(np.abs(od.harmonic(1)))  # the time-step error is there
        assert np.max(err) < 1e-3 * np.max(np.abs(change))
    bare = [harmonic.Orbit(o.coefficients, o.free, o.port_coefficients, o.omega, o.converged, o.residual,
                           o.iterations) for o in disc]
    again = harmonic.step_cases(*geo, ph, np.array([10.0, 20.0]), cc, bare)
    for a, b, d in zip(again, step, disc):
        assert a.converged and np.max(np.abs(a.coefficients - b.coefficients)) < 1e-6 * np.max(
            np.abs(b.coefficients - d.coefficients))
    # a step not accepted goes on with Newton to its tolerance: the orbit Newton finds
    strict = harmonic.step_cases(*geo, ph, np.array([10.0, 20.0]), cc, bare, accept=0.0)
    for o, on in zip(strict, newton):
        assert o.converged and o.residual < 1e-10 and o.iterations >= 2
        assert np.max(np.abs(o.coefficients - on.coefficients)) < 1e-9 * np.max(np.abs(on.coefficients))


def test_newton_from_an_orbit_with_its_state_is_newton_from_its_coefficients():
    # a start's stored forces and tangent replace its first evaluation, to the same orbit
    geo, amps, ph, cd, cc = _opening_setup()
    disc = harmonic.solve_cases(*geo, amps[:1], ph, 20.0, cd[1])
    a = harmonic.solve_cases(*geo, amps[:1], ph, 20.0, cc[1], starts=disc)[0]
    b = harmonic.solve_cases(*geo, amps[:1], ph, 20.0, cc[1], starts=[disc[0].coefficients])[0]
    assert a.converged and b.converged and a.iterations == b.iterations
    assert np.max(np.abs(a.coefficients - b.coefficients)) < 1e-12 * np.max(np.abs(b.coefficients))


def test_correction_uses_the_stepped_continuous_orbit(monkeypatch):
    # where a copy starts on its discrete orbit, the correction's continuous orbit is the step's
    # (no second Newton), and the discrete orbit's state is dropped once used
    m = from_dict(reference("hb_opening_truth.json")["material"])
    model = model_for("accurate")
    pos = _relaxed(m, model)
    orbit._CACHE.clear()
    calls = []
    real = harmonic.solve_cases

    def counted(*a, **kw):
        calls.append(kw.get("starts"))
        return real(*a, **kw)
    monkeypatch.setattr(harmonic, "solve_cases", counted)
    corr, used, gd, lin = orbit.correction(m, model, pos, [20.0], [m.output_index])
    assert used[20.0].any() and all(s is None for s in calls)
    assert all(o.tangent is None for o in orbit._CACHE.values())
    orbit._CACHE.clear()


def test_stepped_correction_where_one_step_is_not_enough(monkeypatch):
    # random material 3 of bench.speed.random_materials(50, default_rng(0)), case 11 at omega 20:
    # one step from its discrete orbit leaves 17% of the change (a contact's switching moves), so
    # the step is not accepted and Newton goes on; the correction is then Newton's (the one step
    # alone was 2.3e-4 off here)
    from granwork.bench import speed as bench
    m = bench.random_materials(50, np.random.default_rng(0))[3]
    model = model_for("accurate")
    pos = _relaxed(m, model)
    orbit._CACHE.clear()
    # that period-1 orbit is unstable (multiplier 1.016 on a finer tangent; the default starts past
    # its flip, test_a_multiplier_near_one_is_confirmed_on_a_finer_tangent): accepted here, so the
    # stepped correction of the period-1 orbit is what is checked
    monkeypatch.setattr(orbit, "CONFIRMED_ERROR", 0.05)
    corr, used = orbit.correction(m, model, pos, [20.0], [m.output_index])[:2]
    assert used[20.0][CASES.index("11")]
    items = [(c, 20.0) for c in CASES if used[20.0][CASES.index(c)]]
    orbit._CACHE.clear()
    disc = orbit.items_orbits(m, model, pos, items, orbit.START_HARMONICS, exact=True)
    cont = orbit.items_orbits(m, model, pos, items, orbit.START_HARMONICS, exact=False, starts=dict(zip(items, disc)))
    col = int(np.flatnonzero(disc[0].free == 2 * m.output_index)[0])
    for (c, _), od, oc in zip(items, disc, cont):
        ref = (abs(oc.harmonic(1)[col]) - abs(od.harmonic(1)[col])) / port_amplitudes(c, model.amplitude).sum()
        assert abs(corr[20.0][CASES.index(c), 0] - ref) < 1e-6
    orbit._CACHE.clear()


def test_newton_from_rest_starts_on_the_linear_response():
    # _System.linear_starts: the at-rest linear response to the ports' motion, which Newton from
    # rest starts on; at a tiny drive it is the orbit itself (measured 1.3e-5 of it: the nonlinearity)
    m = _random_material()
    model = model_for("accurate", amplitude=1e-6)
    pos = _relaxed(m, model)
    lat = m.lattice
    ports = [m.source_index, m.input1, m.input2]
    c = harmonic.continuous_c(20.0, 4, model.mass, model.damping)
    o = harmonic.solve(pos, m.k, lat.diameter, lat.lx, lat.ly, ports, port_amplitudes("11", 1e-6), port_phases(0.0),
                       20.0, c)
    sys_ = harmonic._System(pos, m.k, lat.diameter, lat.lx, lat.ly, ports, port_phases(0.0), 4, "published",
                            "harmonic", None)
    x = sys_.linear_starts([o.port_coefficients], c[None])[0]
    assert o.converged and np.max(np.abs(x - o.coefficients)) < 1e-4 * np.max(np.abs(o.coefficients))
    assert np.max(np.abs(o.coefficients)) > 1e-8


@pytest.mark.parametrize("restart", [60, 7])
def test_gmres_cases_solves_each_system_to_its_own_residual(restart):
    # systems of different difficulty stop at different Krylov sizes; restart 7 forces cycles
    rng = np.random.default_rng(3)
    c, n = 4, 40
    A = np.array([np.eye(n) * 3 + s * rng.normal(size=(n, n)) / np.sqrt(n) for s in (0.1, 0.5, 1.0, 1.5)])
    M = np.linalg.inv(A + 0.05 * rng.normal(size=(c, n, n)) / np.sqrt(n))
    b = rng.normal(size=(c, n)) * np.array([1.0, 1e3, 1e-3, 1.0])[:, None]
    calls = []

    def apply(idx, V):
        calls.append(tuple(idx))
        return np.einsum("aij,aj->ai", A[idx], V)

    for pre in (lambda idx, V: np.einsum("aij,aj->ai", M[idx], V), lambda idx, V: V):
        for rtol in (1e-2, 1e-8):
            x = harmonic.gmres_cases(apply, pre, b, rtol, restart=restart, cycles=20)
            res = np.linalg.norm(b - np.einsum("aij,aj->ai", A, x), axis=1) / np.linalg.norm(b, axis=1)
            assert np.all(res <= rtol * (1 + 1e-6)), res
            assert np.all(res > 0)
    assert any(len(i) < c for i in calls)  # the easy systems left the products early
    # the default cycles bound the products (Newton's steps: harmonic.GMRES_CYCLES); only restart 7
    # needs a second cycle here, so this checks the default is wired, not its value
    calls.clear()
    x = harmonic.gmres_cases(apply, lambda idx, V: V, b, 1e-12, restart=restart)
    assert len(calls) <= (restart + 1) * harmonic.GMRES_CYCLES  # a true residual a cycle
    res = np.linalg.norm(b - np.einsum("aij,aj->ai", A, x), axis=1) / np.linalg.norm(b, axis=1)
    assert np.all(res < 1)  # an unfinished solve still lowers every residual


def test_newton_last_step_evaluates_the_forces_alone(monkeypatch):
    # a step predicted to be the last (err <= sqrt(tol)) is evaluated without tangents: the
    # same orbit to the bit as with every evaluation's tangents, fewer tangents evaluated
    geo, amps, ph, cd, _ = _opening_setup()
    real = harmonic._Forces.at
    seen = []

    def counted(self, q, keep=None, hessian=True):
        seen.append(hessian)
        return real(self, q, keep, hessian)
    monkeypatch.setattr(harmonic._Forces, "at", counted)
    lean = harmonic.solve_cases(*geo, amps, ph, np.array([10.0, 20.0]), cd)
    assert False in seen
    monkeypatch.setattr(harmonic._Forces, "at", lambda self, q, keep=None, hessian=True: real(self, q, keep))
    full = harmonic.solve_cases(*geo, amps, ph, np.array([10.0, 20.0]), cd)
    for a, b in zip(lean, full):
        assert a.converged and a.iterations == b.iterations and np.array_equal(a.coefficients, b.coefficients)
        assert np.array_equal(a.forces, b.forces) and not np.array_equal(a.tangent, b.tangent)


def test_opening_ratios_are_the_per_case_opening_amplitudes():
    # orbit.opening_ratios (the "opening" screen every material pays): the contacts once and
    # every case in one call, the same numbers as packing.opening_amplitude case by case
    m = _random_material()
    model = model_for("accurate")
    pos = _relaxed(m, model)
    lat = m.lattice
    orbit._RATIOS.clear()
    got = orbit.opening_ratios(m, model, pos, full_scene([10.0, 20.0]))
    u = discrete.responses(m, model, pos, [10.0, 20.0], False)
    want = [model.amplitude / float(linear.opening_amplitude(pos, lat.diameter, lat.lx, lat.ly, u[j, i], model.amplitude))
            for j in range(2) for i in range(len(CASES))]
    scene = full_scene([10.0, 20.0])
    order = {(c, w): r for (c, w), r in zip(scene, got)}
    assert [order[(c, w)] for w in (10.0, 20.0) for c in CASES] == want
    orbit._RATIOS.clear()


def test_orbit_past_a_fold_is_found_by_scaled_restarts(monkeypatch):
    # tests/data/hb_fold_truth.json: case 01 at omega 20 is past a fold of the response; without
    # the restarts of harmonic.JUMP_SCALES Newton and the continuation fail and the MD start fell
    # back to the linear state (gain error 0.13 after the default settle). (The pseudo-transient
    # rescue, tried first, finds it too: switched off here, as where it fails.)
    data = reference("hb_fold_truth.json")
    m = from_dict(data["material"])
    model = model_for("accurate")
    pos = _relaxed(m, model)
    t = np.array(data["truth"]["20.0"])[CASES.index(data["case"])]
    orbit._CACHE.clear()
    monkeypatch.setattr(harmonic, "PTC_STEPS", 0)  # the rescues after the pseudo-transient one
    monkeypatch.setattr(orbit, "_CACHE", OrderedDict())  # (orbits of this setting only)
    monkeypatch.setattr(harmonic, "JUMP_SCALES", ())
    stalled = orbit.case_orbit(m, model, pos, data["case"], 20.0)
    assert not stalled.converged
    monkeypatch.setattr(harmonic, "JUMP_SCALES", (2.0, 3.0))
    orbit._CACHE.clear()
    o = orbit.case_orbit(m, model, pos, data["case"], 20.0)
    assert o.converged
    g = harmonic.orbit_gains([o], m.output_index, o.free, model.amplitude, [data["case"]])[0]
    assert abs(g - t) / max(t, 0.1) < data["hb_tolerance"]


@pytest.fixture
def fresh_orbits(monkeypatch):
    """An empty orbit cache for the test alone (restored even when an assertion fails)."""
    monkeypatch.setattr(orbit, "_CACHE", OrderedDict())


@pytest.fixture
def flip(fresh_orbits):
    """tests/data/hb_flip_truth.json (held4 #3): (data, material, accurate model, relaxed packing,
    the omega-20 scene, the index of its case 11). Case 11 at omega 20 has a periodic orbit (gain
    0.119) with a Floquet multiplier of -1.07 (measured 1.0746 from above); the MD started on it
    stayed about 16 time units, then left for the packing's steady state (0.1157)."""
    data = reference("hb_flip_truth.json")
    m = from_dict(data["material"])
    model = model_for("accurate")
    return data, m, model, _relaxed(m, model), full_scene([20.0]), CASES.index(data["case"])


def test_unstable_orbit_is_not_an_md_start(flip, monkeypatch):
    # where no period-2 orbit is found (the doubling's starts taken away here) the start refuses
    # the unstable orbit and says so; the other cases' orbits there are stable
    data, m, model, pos, scene, r = flip
    monkeypatch.setattr(harmonic, "DOUBLING_SCALES", ())
    states, on = orbit.initial_states(m, model, pos, scene, "always")
    exact = model.damping_scheme in discrete.SCHEMES
    orbs = orbit.items_orbits(m, model, pos, scene, orbit.START_HARMONICS, exact, stability=True)  # kept
    assert orbs[r].converged and orbit.unstable(orbs[r]) and orbs[r].period == 1
    assert abs(orbit.multiplier(orbs[r], model) - data["multiplier"]) < 1e-3  # on its own 64 samples
    assert 1.06 < orbs[r].multiplier < 1.075  # confirmed at 256 samples: 1.0695 (512: 1.067)
    assert on[r] == "linear (orbit unstable)"
    assert np.array_equal(states[r], discrete.initial_states(m, model, pos, scene)[r])
    for i, o in enumerate(orbs):
        if i != r:
            assert o.converged and o.multiplier < 1.0 and on[i] == "orbit"
    # the correction of that case is the linear one, the others' the orbit's
    used = orbit.correction(m, model, pos, [20.0], [m.output_index])[1][20.0]
    assert list(used) == [i != r for i in range(4)]


def test_period_doubled_orbit_past_the_flip(flip):
    # the orbit the packing settles on has period 2T; harmonic balance at omega / 2 from the
    # unstable orbit plus its flip mode finds it (stable: 0.88 over 2T), and its gain at the
    # drive's frequency is the truth's (discrete orbit measured 1.2e-3 off, the continuous one
    # 7.6e-4; the unstable orbit 2.7e-2)
    data, m, model, pos, scene, r = flip
    states, on = orbit.initial_states(m, model, pos, scene, "opening")
    assert on[r] == "orbit (period doubled)"
    o = orbit.items_orbits(m, model, pos, [scene[r]], orbit.START_HARMONICS, True, stability=True)[0]
    assert o.period == 2 and o.omega == 10.0 and o.converged and not orbit.unstable(o) and o.multiplier < 0.95
    assert o.coefficients.shape[0] == 4 * orbit.START_HARMONICS + 1
    # a true subharmonic, not the period-1 orbit again (measured: harmonic 1 of omega / 2 at 5.7%
    # of the drive's harmonic)
    odd = np.abs(o.harmonic(1)).max()
    assert odd > 0.02 * np.abs(o.at_drive()).max()
    corr, used, gd, _ = orbit.correction(m, model, pos, [20.0], [m.output_index])
    assert used[20.0][r]
    t = data["truth"]["20.0"][r]
    assert abs(gd[20.0][r, 0] - t) / max(t, 0.1) < 2e-3
    assert abs(gd[20.0][r, 0] + corr[20.0][r, 0] - t) / max(t, 0.1) < 1e-3


def test_orbits_do_not_depend_on_the_calls_before(flip):
    # the orbit Newton finds and the one an MD start uses are kept apart: an earlier plain call
    # does not keep the start from its period-2 orbit, and the start does not change what a
    # later plain call (the continuous gains, the harmonic engine) returns
    data, m, model, pos, scene, r = flip
    plain = orbit.items_orbits(m, model, pos, [scene[r]], orbit.START_HARMONICS, True)[0]
    assert plain.period == 1 and plain.multiplier is None
    assert orbit.initial_states(m, model, pos, scene, "opening")[1][r] == "orbit (period doubled)"
    assert orbit.items_orbits(m, model, pos, [scene[r]], orbit.START_HARMONICS, True)[0].period == 1
    first = orbit.gains(m, model, pos, [20.0])[0][20.0][r]
    orbit._CACHE.clear()
    orbit.initial_states(m, replace(model, damping_scheme="published"), pos, scene, "opening")
    assert orbit.gains(m, model, pos, [20.0])[0][20.0][r] == first


@pytest.mark.lammps
def test_md_started_past_the_flip_against_the_truth(flip):
    # measured 2.7e-4 from the truth (on the unstable orbit 2.7e-2, from the linear start 0.29);
    # the estimate 4.2e-4 (1.3e-2 while the window's halves and windows held odd numbers of
    # periods and the subharmonic leaked into them: adaptive._halves, _windows)
    from granwork.evaluation import evaluate, make_engine
    data, m, model, *_ = flip
    ev = evaluate(m, model, [20.0], make_engine("lammps"))
    assert ev.ok and ev.start[20.0][data["case"]] == "orbit (period doubled)"
    t = np.array(data["truth"]["20.0"])
    e = np.max(np.abs(ev.gains[20.0] - t) / np.maximum(t, 0.1))
    assert e < 1e-3 and e <= ev.error_estimate[20.0] <= 10 * max(e, 1e-3)


@pytest.mark.lammps
def test_md_estimate_bounds_the_error_where_the_orbit_is_unstable(flip, monkeypatch):
    # without the period-2 orbit the copy starts on the linear state, and after the default
    # settle the run is still far from the packing's steady state (measured 0.29 off); its
    # estimate takes that transient as undecayed (0.74)
    from granwork.evaluation import evaluate, make_engine
    data, m, model, *_ = flip
    monkeypatch.setattr(harmonic, "DOUBLING_SCALES", ())
    ev = evaluate(m, model, [20.0], make_engine("lammps"))
    assert ev.ok and ev.start[20.0][data["case"]] == "linear (orbit unstable)"
    t = np.array(data["truth"]["20.0"])
    e = np.max(np.abs(ev.gains[20.0] - t) / np.maximum(t, 0.1))
    assert ev.error_estimate[20.0] >= e


def test_stability_of_an_orbit_kept_without_its_tangent(best_seed1):
    # a continuous orbit is kept without its tangent (the harmonic engine's gains); a later call
    # asking for its stability solves it again from itself and checks it
    m = from_dict(best_seed1)
    model = model_for("accurate", amplitude=3e-3)
    pos = _relaxed(m, model)
    orbit._CACHE.clear()
    a = orbit.items_orbits(m, model, pos, [("11", 20.0)], 4)[0]
    assert a.converged and a.tangent is None and a.multiplier is None
    b = orbit.items_orbits(m, model, pos, [("11", 20.0)], 4, stability=True)[0]
    assert b.converged and b.multiplier is not None and 0 < b.multiplier < 1.0
    assert np.max(np.abs(b.coefficients - a.coefficients)) < 1e-8 * np.max(np.abs(a.coefficients))
    orbit._CACHE.clear()


def test_an_unstable_verdict_is_confirmed_on_a_finer_tangent(fresh_orbits):
    # at amplitude 1e-2 many contacts switch within a period: this orbit's own 64 tangent samples
    # gave a multiplier of 1.23, a tangent at 128-1024 samples 0.89-0.90 (stable); the start
    # refused it before the confirmation (the stress test's error 8.5e-3 -> 9.3e-2)
    from granwork.bench.speed import random_materials
    m = random_materials(1, np.random.default_rng(5))[0]
    model = model_for("accurate", amplitude=1e-2)
    pos = _relaxed(m, model)
    scene = (("10", 10.0),)
    o = orbit.items_orbits(m, model, pos, scene, orbit.START_HARMONICS, True)[0]
    assert o.converged and orbit.multiplier(o, model) > 1.1
    states, on = orbit.initial_states(m, model, pos, scene, "always")
    checked = orbit.items_orbits(m, model, pos, scene, orbit.START_HARMONICS, True, stability=True)[0]
    assert on == ["orbit"] and 0.85 < checked.multiplier < 0.95


def test_a_finer_step_starts_from_the_orbit_at_the_other_step(fresh_orbits, monkeypatch):
    """A second run at a finer step (granwork.adaptive) needs the discrete orbits at that step:
    Newton starts from the orbit kept at the first step (the operators differ by the time-step
    error only), the fold case (hb_fold_truth.json, case 01 at omega 20) without its restarts,
    to the orbit a cold solve finds; an orbit that failed at the other step is not tried again."""
    from dataclasses import replace
    data = reference("hb_fold_truth.json")
    m = from_dict(data["material"])
    model = model_for("accurate")
    pos = _relaxed(m, model)
    item = [(data["case"], 20.0)]
    coarse = orbit.items_orbits(m, model, pos, item, orbit.START_HARMONICS, True)[0]
    assert coarse.converged and coarse.restarted
    fine_model = replace(model, dt_ratio=160.0)
    warm = orbit.items_orbits(m, fine_model, pos, item, orbit.START_HARMONICS, True)[0]
    orbit._CACHE.clear()
    cold = orbit.items_orbits(m, fine_model, pos, item, orbit.START_HARMONICS, True)[0]
    assert warm.converged and cold.converged and cold.restarted
    assert warm.iterations < cold.iterations
    assert np.max(np.abs(warm.coefficients - cold.coefficients)) < 1e-8 * np.max(np.abs(cold.coefficients))
    # a failed orbit at the other step is returned as it is, not solved again
    orbit._CACHE.clear()
    with monkeypatch.context() as mp:  # (undo would restore the module's cache as well)
        mp.setattr(harmonic, "JUMP_SCALES", ())
        mp.setattr(harmonic, "PTC_STEPS", 0)
        failed = orbit.items_orbits(m, model, pos, item, orbit.START_HARMONICS, True)[0]
    assert not failed.converged
    assert orbit.items_orbits(m, fine_model, pos, item, orbit.START_HARMONICS, True)[0] is failed


def test_a_stalled_newton_is_given_up_early(fresh_orbits, monkeypatch):
    """held2 #3 (tests/data/hb_fold_unfound_truth.json): case 01 at omega 20 is past a fold that
    no Newton start finds (the pseudo-transient rescue does, switched off here); every attempt (from the linear start, the continuation's last step, the
    restarts) sits at a residual of about 4e-2 from its second step on. They are given up once the
    residual fell by less than STALL_FALL over STALL_STEPS steps, in a fraction of the MAXITER
    steps each took before, and the same orbit cases that converge converge to the same bits."""
    data = reference("hb_fold_unfound_truth.json")
    m = from_dict(data["material"])
    model = model_for("accurate")
    pos = _relaxed(m, model)
    items = [(c, 20.0) for c in CASES]
    monkeypatch.setattr(harmonic, "PTC_STEPS", 0)  # the attempts after the pseudo-transient rescue (which finds it)
    fast = orbit.items_orbits(m, model, pos, items, orbit.START_HARMONICS, True)
    orbit._CACHE.clear()
    monkeypatch.setattr(harmonic, "STALL_FALL", np.inf)  # never stalled: every attempt to MAXITER
    slow = orbit.items_orbits(m, model, pos, items, orbit.START_HARMONICS, True)
    i = CASES.index(data["case"])
    assert not fast[i].converged and not slow[i].converged
    assert fast[i].iterations <= slow[i].iterations / 2
    for j, (a, b) in enumerate(zip(fast, slow)):
        if j != i:
            assert a.converged and b.converged and a.iterations == b.iterations
            assert np.array_equal(a.coefficients, b.coefficients)


def test_a_shortened_newton_step_is_tried_on_its_forces_alone(flip, monkeypatch):
    """held4 #3 at omega 20 (tests/data/hb_flip_truth.json): case 11's Newton takes 13 steps
    through the kink, most of them halved two or three times. A halved step is tried without
    tangents and the step taken gets them (two tangent evaluations a halved step, where each
    trial cost one before); the orbits are those of every evaluation with its tangents, to the
    bit."""
    data, m, model, pos, scene, i = flip
    items = [(c, 20.0) for c in CASES]
    real = harmonic._Forces.at
    tangents = {"lean": 0, "full": 0}

    def counted(self, q, keep=None, hessian=True, mode="lean"):
        tangents[mode] += len(q) if hessian or mode == "full" else 0
        return real(self, q, keep, hessian or mode == "full")
    monkeypatch.setattr(harmonic._Forces, "at", counted)
    lean = orbit.items_orbits(m, model, pos, items, orbit.START_HARMONICS, True)
    assert lean[i].converged and lean[i].iterations >= 10
    orbit._CACHE.clear()
    monkeypatch.setattr(harmonic._Forces, "at", lambda self, q, keep=None, hessian=True:
                        counted(self, q, keep, hessian, "full"))
    full = orbit.items_orbits(m, model, pos, items, orbit.START_HARMONICS, True)
    assert tangents["lean"] < 0.7 * tangents["full"]
    for a, b in zip(lean, full):
        assert a.converged and a.iterations == b.iterations and np.array_equal(a.coefficients, b.coefficients)
        assert np.array_equal(a.forces, b.forces)


def test_correction_of_a_run_of_some_cases_solves_only_their_orbits(monkeypatch):
    # a re-run of some of the cases (adaptive.measure): the correction solves no orbit at the
    # re-run's model for the others, which keep the linear correction (their gains are the
    # first run's); the driven ones' corrections are the full call's to Newton's tolerance
    m = from_dict(reference("hb_opening_truth.json")["material"])
    model = model_for("accurate")
    pos = _relaxed(m, model)
    orbit._CACHE.clear()
    full, used_full = orbit.correction(m, model, pos, [20.0], [m.output_index])[:2]
    on = [c for c in CASES if used_full[20.0][CASES.index(c)]]
    assert len(on) >= 2
    orbit._CACHE.clear()
    solved = []
    real = harmonic.solve_cases

    def counted(*a, **kw):
        solved.append(len(a[6]))  # port_amplitudes: one row per case
        return real(*a, **kw)
    monkeypatch.setattr(harmonic, "solve_cases", counted)
    items = [(c, 20.0) for c in on[1:]]
    corr, used, gd, lin = orbit.correction(m, model, pos, [20.0], [m.output_index], items=items)
    i0 = CASES.index(on[0])
    assert sum(solved) == len(items) and not used[20.0][i0] and np.isnan(gd[20.0][i0]).all()
    assert corr[20.0][i0, 0] == lin[20.0][i0, 0]
    rest = [CASES.index(c) for c in on[1:]]
    assert used[20.0][rest].all() and np.allclose(corr[20.0][rest], full[20.0][rest], rtol=0, atol=1e-8)
    orbit._CACHE.clear()


def test_a_case_past_a_fold_is_rescued_on_its_own(fresh_orbits):
    """held2 #2 at omega 20 (tests/data/hb_fold_truth.json): cases 01 and 11 are past a fold
    (their first Newton fails, the pseudo-transient rescue finds both); each case's orbit is the
    same solved alone as among all four (to Newton's tolerance: the batch shares the forcing of
    its linear solves), so what the orbit cache keeps does not depend on the calls before."""
    data, m, model, pos = _truth_case("hb_fold_truth.json")
    items = [(c, 20.0) for c in CASES]
    together = orbit.items_orbits(m, model, pos, items, orbit.START_HARMONICS, True)
    assert all(o.converged for o in together)
    assert [o.restarted for o in together] == [False, True, False, True]
    t = np.array(data["truth"]["20.0"])
    g = harmonic.orbit_gains(together, m.output_index, together[0].free, model.amplitude, CASES)
    past = [1, 3]  # the rescued orbits at the truth's (the others: the discrete orbits' time-step error)
    assert np.all(np.abs(g[past] - t[past]) / np.maximum(t[past], 0.1) < data["hb_tolerance"])
    for it, o in zip(items, together):
        orbit._CACHE.clear()
        alone = orbit.items_orbits(m, model, pos, [it], orbit.START_HARMONICS, True)[0]
        assert alone.converged and alone.restarted == o.restarted
        assert np.max(np.abs(alone.coefficients - o.coefficients)) <= 1e-8 * np.max(np.abs(o.coefficients))


def test_force_stacks_anchored_on_the_packing_select_their_pairs_once():
    """harmonic._Forces with the relaxed packing as anchor: configurations within dense.DRIFT of
    it, in calls of any size whose rows hold different configurations each time, are rows of one
    one-material stack that selects its pairs once (one dense.within_reach in all), with the same
    forces and Hessians as a stack whose every row is its own reference; calls with a row past
    the drift take one stack of twice the drift, with the same numbers."""
    from granwork.linear import batch, dense
    m = _random_material()
    model = model_for("accurate")
    pos = _relaxed(m, model)
    lat = m.lattice
    q0 = pos.ravel()
    rng = np.random.default_rng(0)
    args = (m.k, lat.diameter, lat.lx, lat.ly, model.mixing, contact_law(model))
    anchored = harmonic._Forces(*args, anchor=q0)
    calls = []
    real = dense.within_reach
    dense.within_reach = lambda *a, **k: calls.append(1) or real(*a, **k)
    try:
        for t, rows in enumerate((64, 128, 64, 192, 64, 32)):
            # rows 0.06 D to either side of the packing in turn, plus small noise
            q = q0 + rng.normal(0, 1e-3 * lat.diameter, (rows, len(q0)))
            q[:, 0::2] += (-1) ** t * 0.06 * lat.diameter
            fa, ha = anchored.at(q)
            plain = batch._Stack(np.tile(m.k, (rows, 1)), lat.diameter, lat.lx, lat.ly, model.mixing)
            _, g, hp, _ = plain.at(np.arange(rows), q, lift=False)
            assert np.array_equal(fa, -g) and np.array_equal(ha, hp)
            calls.pop()  # the plain stack's own selection
        assert len(calls) == 1  # the anchored stack's, as it was made
        for t in range(3):  # a sample past the drift: the stack of drift 2 DRIFT, made once
            q = q0 + rng.normal(0, 1e-3 * lat.diameter, (64, len(q0)))
            q[5 + t, 0] += (0.12 + 0.03 * t) * lat.diameter
            fa, ha = anchored.at(q)
            plain = batch._Stack(np.tile(m.k, (64, 1)), lat.diameter, lat.lx, lat.ly, model.mixing)
            _, g, hp, _ = plain.at(np.arange(64), q, lift=False)
            assert np.array_equal(fa, -g) and np.array_equal(ha, hp)
            calls.pop()
        assert len(calls) == 2 and sorted(anchored._stacks) == [0, 1]
    finally:
        dense.within_reach = real


def test_pseudo_transient_rescue_reaches_the_orbit_no_newton_start_finds(fresh_orbits, monkeypatch):
    """held2 #3 at omega 20 (tests/data/hb_fold_unfound_truth.json), case 01, continuous model:
    Newton from the linear start, the continuation and the scaled restarts all stall (a fold), where pseudo-transient continuation from rest reaches the orbit the
    packing settles on (measured: gain 0.4390 at 8 harmonics against the truth's 0.4383, the
    truncation; 13 steps). The cases whose Newton converged are not touched (the same bits)."""
    data, m, model, pos = _truth_case("hb_fold_unfound_truth.json")
    items = [(c, 20.0) for c in CASES]
    i = CASES.index(data["case"])
    t = np.array(data["truth"]["20.0"])
    got = orbit.items_orbits(m, model, pos, items)
    assert got[i].converged and got[i].restarted
    g = harmonic.orbit_gains(got, m.output_index, got[0].free, model.amplitude, CASES)
    assert abs(g[i] - t[i]) / max(t[i], 0.1) < 2e-3
    monkeypatch.setattr(harmonic, "PTC_STEPS", 0)
    orbit._CACHE.clear()
    without = orbit.items_orbits(m, model, pos, items)
    assert not without[i].converged
    for j in range(len(CASES)):
        if j != i:
            assert not got[j].restarted and np.array_equal(without[j].coefficients, got[j].coefficients)


def test_slow_flow_is_the_envelope_operator_of_the_continuous_model():
    # x = Re(z e^{i h w t}), z slow: m x'' + B x' = Re((c_h z + (B + 2 i m h w) z') e^{i h w t})
    w, mass, damping = 20.0, 1.3, 0.7
    c = harmonic.continuous_c(w, 4, mass, damping)
    got = harmonic._slow_flow(np.array([c, 2 * c]), np.array([w, w]))
    h = np.arange(5)
    assert np.allclose(got[0], damping + 2j * mass * w * h, rtol=1e-12, atol=0)
    assert np.allclose(got[1], 2 * got[0], rtol=1e-12, atol=0)


def test_a_multiplier_near_one_is_confirmed_on_a_finer_tangent(fresh_orbits):
    """tests/data/hb_near_one_truth.json (random material rng 0 #3), case 11 at omega 20: the
    period-1 orbit's multiplier on its own samples is 1.009, within floquet.MULTIPLIER_ERROR of 1
    (taken as stable before); on CONFIRM_SAMPLES a period it is 1.016, unstable beyond
    CONFIRMED_ERROR, and the start is the stable period-2 orbit past its flip."""
    data, m, model, pos = _truth_case("hb_near_one_truth.json")
    item = [(data["case"], 20.0)]
    o = orbit.items_orbits(m, model, pos, item, orbit.START_HARMONICS, True)[0]
    own = orbit.multiplier(o, model, orbit._mass(m, model, True))
    assert 1.0 < own <= 1.0 + floquet.MULTIPLIER_ERROR
    checked = orbit.items_orbits(m, model, pos, item, orbit.START_HARMONICS, True, stability=True)[0]
    assert checked.period == 2 and checked.multiplier < 1.0
    on = orbit.initial_states(m, model, pos, full_scene([20.0]), "opening")[1]
    assert on[CASES.index(data["case"])] == "orbit (period doubled)"


@pytest.mark.lammps
def test_md_started_past_the_confirmed_flip_against_the_truth(fresh_orbits, monkeypatch):
    """The same material by the default: the copy started past the flip is 2.7e-4 from the
    converged truth (measured; tolerance 5e-4), the one started on the period-1 orbit (accepted
    when the finer tangent's 1.016 is taken as within the error, CONFIRMED_ERROR 0.05) 1.6e-3."""
    from granwork.evaluation import evaluate, make_engine
    data = reference("hb_near_one_truth.json")
    m = from_dict(data["material"])
    t = np.array(data["truth"]["20.0"])
    i = CASES.index(data["case"])
    eng = make_engine("lammps")

    def err():
        orbit._CACHE.clear()
        ev = evaluate(m, model_for("accurate"), [20.0], eng)
        return abs(ev.gains[20.0][i] - t[i]) / max(t[i], 0.1), ev.start[20.0][data["case"]]
    e, start = err()
    assert start == "orbit (period doubled)" and e < 5e-4
    monkeypatch.setattr(orbit, "CONFIRMED_ERROR", 0.05)
    e1, start1 = err()
    assert start1 == "orbit" and e1 > 1e-3


def test_an_unstable_restarted_orbit_is_not_an_md_start(fresh_orbits):
    """tests/data/hb_unstable_restart_truth.json (fold9012 #8) at omega 20: the orbit the
    pseudo-transient rescue finds for case 11 past its fold is unstable (multiplier 1.014 on the
    finer tangent; the packing leaves it: 2.1e-2 off the truth when started there), so that copy
    starts on the linear state and says so; case 10's restarted orbit (1.005) is a start."""
    data, m, model, pos = _truth_case("hb_unstable_restart_truth.json")
    on = orbit.initial_states(m, model, pos, full_scene([20.0]), "opening")[1]
    assert on[CASES.index("11")] == "linear (orbit unstable)"
    assert on[CASES.index("10")] == "orbit (restarted)"
