"""The analyses against the evaluation they must agree with, and their own invariants.

Tolerances: results of the same engine on the same material and frequency must agree to 1e-9
in the gains (the LAMMPS copies of a stacked run are independent; only the summation order of
forces can differ between scenes); LAMMPS's dynamical matrix, written with 8 decimals and made
by central differences, agrees with the analytic Hessian to 1e-6 absolute on entries of size
~4e3 and to 1e-4 in the mode frequencies.
"""
from __future__ import annotations

import json
import re

import numpy as np
import pytest

from granwork import cli
from granwork.md import render
from granwork.analysis import common, modes, particle_map, robustness, sweep
from granwork.md.engine import shared_engine
from granwork.evaluation import evaluate, evaluate_simultaneous, make_engine, run_scene
from granwork.system.material import from_dict
from granwork.system.model import model_for
from granwork.system.drive import Drive, full_scene
from granwork.measure.score import CASES

from conftest import DATA

REF = DATA / "single_nand_seed1.json"
SAME = 1e-9


@pytest.fixture(scope="module")
def best():
    m = json.loads(REF.read_text())["materials"][0]
    return from_dict({k: m[k] for k in ("stiffness", "input1", "input2")})


@pytest.fixture(scope="module")
def best_file(tmp_path_factory, best):
    p = tmp_path_factory.mktemp("mat") / "best.json"
    p.write_text(json.dumps(best.to_dict()))
    return p


@pytest.fixture(scope="module")
def model():
    return model_for("published")


def _cli_json(args, capsys):
    assert cli.main(args) == 0
    return [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.strip()]


# ----------------------------------------------------------------------------- sweep and map

@pytest.mark.lammps
def test_sweep_rows_equal_evaluate_lammps(best_file, tmp_path, capsys):
    rows = _cli_json(["sweep", str(best_file), "--omegas", "9:11", "--out", str(tmp_path / "s"), "--json",
                      "--no-figure", "--fidelity", "published"], capsys)
    assert [r["omega"] for r in rows] == [9.0, 10.0, 11.0]
    for w in (9.0, 10.0, 11.0):
        ev = _cli_json(["evaluate", str(best_file), "--omega", str(w), "--json", "--fidelity", "published"],
                       capsys)[0]
        row = next(r for r in rows if r["omega"] == w)
        for c in CASES:
            assert row["gains"][c] == pytest.approx(ev["gains"][c], abs=SAME)
        assert row["nandness"] == pytest.approx(ev["nandness"], rel=1e-12)
    # the published best material: G = 1.0355, 1.1536, 0.8584, 0.1533 at omega 10 (REFERENCE.md)
    g10 = next(r for r in rows if r["omega"] == 10.0)["gains"]
    assert [round(g10[c], 4) for c in CASES] == [1.0355, 1.1536, 0.8584, 0.1533]


def test_sweep_linear_equals_evaluate_linear(best, model):
    eng = make_engine("linear")
    ws = [5.0, 10.0, 20.0, 33.0]
    sw = sweep.sweep(best, model, ws, eng)
    for w, g in zip(ws, sw.gains):
        np.testing.assert_allclose(g, evaluate(best, model, [w], engine=eng).gains[w], atol=1e-12)


@pytest.mark.lammps
def test_map_rows_equal_evaluate_with_that_output(best, model):
    """Tracking every particle in one set of runs gives each particle the gains a run with it as
    the output gives (LAMMPS)."""
    eng = shared_engine()
    pm = particle_map.particle_map(best, model, [10.0], eng)
    assert set(pm.particles) == set(range(best.n)) - {best.source_index, best.input1, best.input2}
    for p in (best.output_index, 20, 0):
        k = int(np.flatnonzero(pm.particles == p)[0])
        ev = evaluate(best.with_(output=p), model, [10.0], engine=eng)
        np.testing.assert_allclose(pm.gains[10.0][k], ev.gains[10.0], atol=SAME)
        assert pm.fitness[10.0][k] == pytest.approx(ev.fitness(10.0))


def test_map_cli_rows_and_best(best_file, tmp_path, capsys):
    rows = _cli_json(["map", str(best_file), "--omegas", "10", "20", "--engine", "linear", "--json",
                      "--no-figure", "--out", str(tmp_path / "m")], capsys)
    assert len(rows) == 2 * 27 and {r["omega"] for r in rows} == {10.0, 20.0}
    row = next(r for r in rows if r["omega"] == 10.0 and r["particle"] == 27)
    ev = _cli_json(["evaluate", str(best_file), "--omega", "10", "--engine", "linear", "--json"], capsys)[0]
    assert row["fitness"] == ev["fitness"]
    for c in CASES:
        assert row["gains"][c] == pytest.approx(ev["gains"][c], abs=1e-12)
    saved = json.loads((tmp_path / "m" / "map.json").read_text())
    assert saved["excluded"] == [3, 29, 2]


def test_peaks_and_ranges():
    v = np.array([1, 3, 2, 2, 5, 5, 1, np.inf, 0.5])
    assert list(sweep.peaks(v)) == [1, 4, 7]
    assert list(sweep.peaks(np.array([1.0, 1.1, 1.0, 100.0, 1.0]), 0.5, log=True)) == [3]
    assert common.parse_range("1:54", "--omegas") == [float(i) for i in range(1, 55)]
    assert common.parse_range("-100:50:10", "--snr", step_required=True)[-1] == 50.0
    assert common.parse_range("0.5:1.5:0.5", "x") == [0.5, 1.0, 1.5]
    for bad in ("1:", "a:3", "3:1", "1:5:0", "1:5:-1", "1:2:3:4", "nan:3"):
        with pytest.raises(Exception) as err:
            common.parse_range(bad, "--omegas")
        assert "--omegas" in str(err.value)
    with pytest.raises(Exception):
        common.parse_range("5", "--snr", step_required=True)


# ----------------------------------------------------------------------------- render.Drive

def test_plain_drive_items_render_identically(best, model):
    scene = full_scene([10.0, 20.0])
    dscene = tuple(Drive(c, w) for c, w in scene)
    assert render.system(best, model, dscene) == render.system(best, model, scene)
    assert render.case(best, model, dscene, [27]) == render.case(best, model, scene, [27])
    assert render.group_count(best, model, dscene) == render.group_count(best, model, scene)


def test_noise_and_sum_drives_render_numbers_only(best, model):
    z = np.random.default_rng(0).normal(size=model.steps) * 1e-5
    scene = (Drive("11", 10.0, noise={best.input1: z}), Drive("01", 10.0, extra_omegas=(20.0,)))
    text = render.case(best, model, scene, [27])
    vec = [ln for ln in text.splitlines() if " vector [" in ln]
    assert len(vec) == 1
    body = vec[0].split("[", 1)[1].rstrip("]").split(",")
    assert len(body) == model.steps and all(re.fullmatch(r"-?[0-9.e+-]+", v) for v in body)
    assert np.array_equal(np.array(body, float), z)  # repr round-trips bit for bit
    assert "sin(20.0*elapsed" in text
    # a noisy port moves alone; its y is held by explicit zeros (a NULL y would be integrated)
    assert f"group           noise_{best.input1 + 1} id {best.input1 + 1}" in render.system(best, model, scene)
    assert "v_granwork_zero NULL" in text
    with pytest.raises(ValueError):
        render.case(best, model, (Drive("11", 10.0, noise={best.input1: z[:10]}),), [27])


@pytest.mark.lammps
def test_noise_reaches_lammps_and_y_is_held(best, model):
    eng = shared_engine()
    z = {best.input1: np.random.default_rng(1).normal(size=model.steps) * 1e-4}
    z[best.input1][0] = 0.0
    scene = (Drive("10", 10.0, noise=z), Drive("11", 10.0, extra_omegas=(20.0,)))
    run = run_scene(eng, best, model, scene, [best.input1, best.input2])
    t = model.timestep(best.lattice) * np.arange(model.steps)
    x0 = run.relaxed[[best.input1, best.input2], 0]
    got = run.traces[0].x[0]
    np.testing.assert_allclose(got, x0[0] + 1e-3 * np.sin(10 * t) + z[best.input1], atol=1e-15)
    got2 = run.traces[1].x[1]
    np.testing.assert_allclose(got2, x0[1] + 1e-3 * (np.sin(10 * t) + np.sin(20 * t)), atol=1e-15)
    eng.lmp.command(f"variable yin equal y[{best.input1 + 1}]")
    assert eng.lmp.extract_variable("yin") == run.relaxed[best.input1, 1]  # copy 0: noisy port's y held


# ----------------------------------------------------------------------------- robustness

@pytest.mark.lammps
def test_robustness_high_snr_equals_noiseless_lammps(best, model):
    eng = shared_engine()
    rob = robustness.robustness(best, model, 10.0, [300.0], 1, eng, seed=3)
    np.testing.assert_allclose(rob.gains[0, 0], evaluate(best, model, [10.0], engine=eng).gains[10.0], atol=1e-12)
    np.testing.assert_allclose(rob.noiseless, rob.gains[0, 0], atol=1e-12)


def test_robustness_seeds_reproducible_and_noise_matters(best, model):
    eng = make_engine("linear")
    a = robustness.robustness(best, model, 10.0, [10.0, 30.0], 3, eng, seed=5)
    b = robustness.robustness(best, model, 10.0, [10.0, 30.0], 3, eng, seed=5)
    c = robustness.robustness(best, model, 10.0, [10.0, 30.0], 3, eng, seed=6)
    np.testing.assert_array_equal(a.gains, b.gains)
    assert not np.allclose(a.gains, c.gains)
    # G00 has no noisy port: untouched by the noise; the others spread, less at higher SNR
    assert np.ptp(a.gains[:, :, 0]) < 1e-12
    s10, s30 = a.gains[0, :, 1:].std(axis=0), a.gains[1, :, 1:].std(axis=0)
    assert np.all(s10 > 3 * s30) and np.all(s30 > 0)
    # high SNR approaches the noiseless gains (linear: within the FFT estimator's bias, 1e-3)
    hi = robustness.robustness(best, model, 10.0, [250.0], 1, eng, seed=5)
    np.testing.assert_allclose(hi.gains[0, 0], hi.noiseless, atol=1e-3)
    assert a.summary()[0]["trials"] == 3 and a.summary()[0]["failed"] == 0


def test_snr_definitions(model, best):
    dt = model.timestep(best.lattice)
    assert robustness.signal_power("standard", 1e-3, 10.0, dt, 10_000) == pytest.approx(5e-7)
    pub = robustness.signal_power("published", 1e-3, 10.0, dt, 10_000)
    assert pub == pytest.approx(np.mean(1e-3 * np.sin(10.0 * dt * np.arange(10_000))))
    s = robustness.noise_sigma(20.0, 5e-7)
    assert 10 * np.log10(5e-7 / s ** 2) == pytest.approx(20.0)
    z = robustness.standard_noise(1, 2, 100)
    assert z.shape == (4, 3, 100) and np.all(z[..., 0] == 0)
    np.testing.assert_array_equal(z, robustness.standard_noise(1, 2, 100))
    assert not np.array_equal(z, robustness.standard_noise(1, 3, 100))


@pytest.mark.parametrize("args, field", [
    (["--snr", "10:0:5"], "--snr"), (["--snr", "0:10"], "--snr"), (["--snr", "a:b:c"], "--snr"),
    (["--snr", "0:10:0"], "--snr"), (["--snr", "0:10:5", "--trials", "0"], "--trials"),
    (["--snr", "0:10:5", "--trials", "x"], "--trials"), (["--snr", "0:10:5", "--seed", "-1"], "--seed"),
])
def test_robustness_bad_input_one_line_exit_2_nothing_written(best_file, tmp_path, capsys, args, field):
    out = tmp_path / "never"
    try:
        code = cli.main(["robustness", str(best_file), "--out", str(out), *args])
    except SystemExit as exc:  # argparse's own errors leave through the parser, with status 2
        code = exc.code
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and field in err and err.startswith("granwork: error:")
    assert not out.exists()


# ----------------------------------------------------------------------------- modes

@pytest.mark.lammps
def test_lammps_dynamical_matrix_equals_analytic_hessian(best, model):
    eng = shared_engine()
    D, relaxed = modes.lammps_matrix(best, model, eng)
    H = modes.analytic_matrix(best, model, relaxed)
    assert np.abs(H).max() > 1e3
    np.testing.assert_allclose(D, H, atol=1e-6)
    a = modes.modes(best, model, eng, "analytic")
    b = modes.modes(best, model, eng, "lammps")
    np.testing.assert_allclose(a.omegas[1:], b.omegas[1:], atol=1e-4)
    assert abs(a.omegas[0]) < 1e-2 and abs(b.omegas[0]) < 1e-1  # the x translation of the periodic box
    lo, hi, _ = a.gap
    assert (lo, hi) == pytest.approx(b.gap[:2], abs=1e-4) and hi > lo


def test_modes_hold_ports_and_gap():
    w = np.array([0.0, 1e-6, 1.0, 2.0, 5.0, 5.5])
    assert modes.largest_gap(w)[:2] == (2.0, 5.0)
    m = from_dict({"stiffness": [5.0] * 30, "input1": 0, "input2": 1})
    eng = make_engine("linear")
    model = model_for("published")
    free = modes.modes(m, model, eng)
    held = modes.modes(m, model, eng, held=(3, 0, 1))
    assert len(free.omegas) == 60 and len(held.omegas) == 54
    assert held.omegas[0] > 0.1  # holding ports pins the translation mode
    # interlacing: removing DOFs cannot raise the top frequency
    assert held.omegas[-1] <= free.omegas[-1] + 1e-9


# ----------------------------------------------------------------------------- simultaneous

def _summed_drive_gains_in_time(m, model, relaxed, omegas, t_settle=30.0, periods=10):
    """Gains at each omega of the linearised packing driven by the SUM of the drives, from a time
    integration (scipy's DOP853) of m x'' = -H x - B x' with the ports' x prescribed, started at
    rest; each omega's amplitude is a least-squares fit of [1, cos, sin] at every omega over
    whole periods of the lowest one after ``t_settle`` (transients decay as e^{-B t / 2m}: 3e-7)."""
    from scipy.integrate import solve_ivp
    from granwork.linear import packing as linear
    lat = m.lattice
    H = linear.hessian(relaxed, m.k, lat.diameter, lat.lx, lat.ly, model.mixing, model.contact)
    ports = [m.source_index, m.input1, m.input2]
    free = np.setdiff1d(np.arange(2 * m.n), [2 * p + a for p in ports for a in (0, 1)])
    hff, hfp = H[np.ix_(free, free)], H[np.ix_(free, 2 * np.array(ports))]
    t_end = t_settle + periods * 2 * np.pi / min(omegas)
    t = np.linspace(t_settle, t_end, 4000)
    basis = np.column_stack([np.ones_like(t)] + [f(w * t) for w in omegas for f in (np.cos, np.sin)])
    out = free.tolist().index(2 * m.output_index)
    gains = {w: [] for w in omegas}
    for bits in ((0, 0), (0, 1), (1, 0), (1, 1)):
        amp = model.amplitude * np.array([1.0, *bits])

        def rhs(_, z, amp=amp):
            x, v = z[:len(free)], z[len(free):]
            xp = amp * sum(np.sin(w * _) for w in omegas)
            return np.concatenate([v, (-hff @ x - hfp @ xp - model.damping * v) / model.mass])

        sol = solve_ivp(rhs, (0.0, t_end), np.zeros(2 * len(free)), method="DOP853", rtol=1e-10, atol=1e-16,
                        t_eval=t)
        c = np.linalg.lstsq(basis, sol.y[out], rcond=None)[0]
        for j, w in enumerate(omegas):
            gains[w].append(np.hypot(c[1 + 2 * j], c[2 + 2 * j]) / amp.sum())
    return {w: np.array(g) for w, g in gains.items()}


def test_simultaneous_linear_is_superposition(best, model):
    """The linear engine's simultaneous gains (both frequencies in one drive) against a time
    integration of the linearised packing under the summed drive: superposition, checked."""
    eng = make_engine("linear")
    ev = evaluate_simultaneous(best, model, [10.0, 20.0], eng)
    assert ev.ok, ev.reason
    truth = _summed_drive_gains_in_time(best, model, ev.relaxed, [10.0, 20.0])
    for w in (10.0, 20.0):
        np.testing.assert_allclose(ev.gains[w], truth[w], rtol=1e-5)
    assert np.abs(ev.gains[10.0] - ev.gains[20.0]).max() > 0.1  # each gate read at its own omega


@pytest.mark.lammps
def test_simultaneous_lammps_close_to_separate(best, model):
    eng = shared_engine()
    ev = evaluate_simultaneous(best, model, [10.0, 20.0], eng)
    assert ev.ok
    sep = evaluate(best, model, [10.0, 20.0], engine=eng)
    for w in (10.0, 20.0):
        d = np.abs(ev.gains[w] - sep.gains[w])
        assert d.max() < 0.02  # nonlinearity and FFT leakage, measured ~5e-3 for this material
        assert d.max() > 1e-6  # but not the separate runs under another name
    one = evaluate_simultaneous(best, model, [10.0], eng)  # one omega: the plain drive
    np.testing.assert_allclose(one.gains[10.0], sep.gains[10.0], atol=SAME)
