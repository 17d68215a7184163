"""The error model (granwork.measure.errors) against closed forms, and the estimate on real runs."""
import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import reference

from granwork.measure import errors


def test_decay_rate_underdamped_is_b_over_2m():
    # two free DOFs with w^2 = 4 and 9: both underdamped at B = 1, m = 1 -> B/2m
    H = np.diag([4.0, 9.0, 1e3])
    assert errors.decay_rate(H, 1.0, 1.0, np.array([0, 1])) == pytest.approx(0.5)


def test_decay_rate_overdamped_mode_is_slower():
    # B = 10, m = 1, w^2 = 4: roots 5 -+ sqrt(21); the slow one decays at 5 - sqrt(21)
    H = np.diag([4.0, 100.0])
    assert errors.decay_rate(H, 1.0, 10.0, np.array([0, 1])) == pytest.approx(5 - math.sqrt(21))


def test_transient_estimate_decays_at_the_margin_rate():
    a, b = errors.transient(0.1, 4.0, 0.5), errors.transient(0.1, 6.0, 0.5)
    assert b / a == pytest.approx(math.exp(-errors.DECAY_MARGIN * 0.5 * 2.0))


def test_timestep_term_is_second_order_and_keeps_an_uncorrected_linear_part():
    e1 = errors.timestep(0.1, 20.0, 0.002, True, 0.0, "second-order")
    e2 = errors.timestep(0.1, 20.0, 0.001, True, 0.0, "second-order")
    assert e1 / e2 == pytest.approx(4.0)
    assert errors.timestep(0.1, 20.0, 0.001, False, 1e-3, "published") == pytest.approx(e2 + 2e-3)


@pytest.mark.lammps
def test_adaptive_bounds_a_finer_run_on_an_opening_material():
    """Material 20 of seed 12 opens contacts at omega 10 (linear engine off by 90%): the adaptive
    run re-runs it, and its estimate bounds its distance to a run four times finer and longer. With
    the linear start (orbit_start off); the default starts the opening copies on their orbit, and
    one pass is then enough, its estimate bounding the same distance."""
    from granwork.bench.speed import random_materials
    from granwork.evaluation import evaluate, make_engine
    from granwork.system.model import model_for
    m = random_materials(80, np.random.default_rng(12))[20]
    eng = make_engine("lammps")
    ev = evaluate(m, model_for("adaptive", orbit_start="off"), [10.0], eng)
    ref = evaluate(m, model_for("accurate", orbit_start="off", dt_ratio=160.0, settle=36.0, record=4.0), [10.0], eng)
    assert ev.ok and ev.passes > 1
    err = float(np.max(np.abs(ev.gains[10.0] - ref.gains[10.0]) / np.maximum(ref.gains[10.0], 0.1)))
    assert err <= ev.error_estimate[10.0] <= max(10 * err, 2e-3)
    first = evaluate(m, replace(model_for("accurate", orbit_start="off"), rerun_above=None), [10.0], eng)
    assert first.error_estimate[10.0] > 1e-2  # the one-pass estimate sees the opening contacts
    # so the default (rerun_above 1e-2) runs it again as adaptive does: the same runs, the same gains
    rescued = evaluate(m, model_for("accurate", orbit_start="off"), [10.0], eng)
    assert rescued.passes == ev.passes and np.array_equal(rescued.gains[10.0], ev.gains[10.0])
    orb = evaluate(m, model_for("adaptive"), [10.0], eng)
    err = float(np.max(np.abs(orb.gains[10.0] - ref.gains[10.0]) / np.maximum(ref.gains[10.0], 0.1)))
    assert orb.passes == 1 and err <= orb.error_estimate[10.0] <= max(10 * err, 2e-3)


def test_window_tail_extrapolates_a_slow_decay_and_trusts_a_fast_one():
    # three windows 2 time units apart of a transient 0.3 exp(-0.04 t) (held-out material seed
    # 1012 #18 decays at 0.04 against the linear 0.5): the tail left is about 0.3 exp(-0.04 t0)
    rate, lag, t0 = 0.5, 2.0, 6.0
    ref = np.full(4, 0.3)
    slow = np.array([0.3 + 0.3 * math.exp(-0.04 * (t0 - k * lag)) for k in range(3)])[:, None] * np.ones(4)
    left = 0.3 * math.exp(-0.04 * t0) / 0.3  # in the measure: over max(G, 0.1)
    tail = errors.window_tail(slow, lag, rate, ref, np.full(4, 0.01), t0, 1.2)
    assert np.all(tail >= 0.5 * left) and np.all(tail <= 2 * left)
    # the same drift where no contact opens, or decaying at the linear rate: the decay model is kept
    assert np.all(errors.window_tail(slow, lag, rate, ref, np.full(4, 0.01), t0, 0.5) == 0)
    fast = np.array([0.3 + 0.3 * math.exp(-0.5 * (t0 - k * lag)) for k in range(3)])[:, None] * np.ones(4)
    assert np.all(errors.window_tail(fast, lag, rate, ref, np.full(4, 0.01), t0, 1.2) == 0)


def test_md_estimate_takes_the_larger_of_model_and_window_tail():
    base = errors.md_estimate(0.01, 0.0, 4.0, 0.5, 10.0, 0.025)
    assert errors.md_estimate(0.01, 0.0, 4.0, 0.5, 10.0, 0.025, tail=0.3) == pytest.approx(
        base - errors.transient(0.01, 4.0, 0.5) + 0.3)
    assert errors.md_estimate(0.01, 0.0, 4.0, 0.5, 10.0, 0.025, tail=1e-9) == base


def test_window_tail_of_windows_that_swing_about_the_steady_state_is_under_one_change():
    # held-out material seed 3012 #12 at omega 10, case 11: windows 0.328889, 0.328384, 0.328696
    # (latest first) about a truth of 0.328633; the monotone rule's Q_MAX read them as a drift that
    # does not decay and gave 2.9e-2, 180 times the run's error
    g = np.array([0.328889, 0.328384, 0.328696])[:, None] * np.ones(4)
    ref = np.full(4, 0.328633)
    tail = errors.window_tail(g, 1.884, 0.5, ref, np.full(4, 2e-3), 4.0, 2.19)
    d1, d0 = (g[0, 0] - g[1, 0]) / ref[0], (g[1, 0] - g[2, 0]) / ref[0]
    r = abs(d1 / d0)
    assert np.allclose(tail, abs(d1) * r / (1 + r))
    assert np.all(tail >= abs(g[0, 0] - ref[0]) / ref[0]) and np.all(tail < abs(d1))
    # the same changes without the turn of sign are a drift still growing: the monotone rule
    mono = np.array([0.328889, 0.328384, 0.328384 - (0.328696 - 0.328384)])[:, None] * np.ones(4)
    assert np.all(errors.window_tail(mono, 1.884, 0.5, ref, np.full(4, 2e-3), 4.0, 2.19) > 10 * abs(d1))
    # a drift setting in after a small change of the other sign (noise) is still read as a drift
    onset = np.array([0.3300, 0.3286, 0.32864])[:, None] * np.ones(4)
    d1o = (onset[0, 0] - onset[1, 0]) / ref[0]
    assert np.all(errors.window_tail(onset, 1.884, 0.5, ref, np.full(4, 2e-3), 4.0, 2.19) > 10 * abs(d1o))


@pytest.mark.lammps
def test_default_runs_a_flagged_frequency_again_past_an_unfound_fold(monkeypatch):
    """held2 #3 (tests/data/hb_fold_unfound_truth.json): case 01 at omega 20 is driven past a fold
    that no Newton start finds (the pseudo-transient rescue, switched off here, does: the next
    test); one pass from its linear start is 48% off the converged truth, with an estimate of 2.1.
    The default runs that frequency again (estimate above rerun_above) to 1e-3."""
    from collections import OrderedDict
    from granwork.linear import harmonic, orbit
    monkeypatch.setattr(harmonic, "PTC_STEPS", 0)
    monkeypatch.setattr(orbit, "_CACHE", OrderedDict())  # its orbits are not the default's
    from granwork.evaluation import evaluate, make_engine
    from granwork.system.material import from_dict
    from granwork.system.model import model_for
    data = reference("hb_fold_unfound_truth.json")
    m, truth = from_dict(data["material"]), np.array(data["truth"]["20.0"])
    eng = make_engine("lammps")
    one = evaluate(m, replace(model_for("accurate"), rerun_above=None), [20.0], eng)
    ev = evaluate(m, model_for("accurate"), [20.0], eng)

    def err(e):
        return float(np.max(np.abs(e.gains[20.0] - truth) / np.maximum(truth, 0.1)))
    assert one.passes == 1 and err(one) > 0.4 and one.error_estimate[20.0] > 1.0
    assert ev.passes > 1 and err(ev) <= 1e-3 <= ev.error_estimate[20.0] * 10
    assert err(ev) <= ev.error_estimate[20.0]
    # the JSON row says which run the gains come from and of which cases: only the two whose own
    # estimates were above the tolerance (01 past the fold, 11) were run again
    from granwork.evaluation import evaluation_record
    rerun = evaluation_record(ev, 20.0)["rerun"]
    assert rerun == ev.reruns[20.0] and rerun["settle"] > 4.0 and rerun["cases"] == ["01", "11"]
    # the kept cases' gains are the first run's, bit for bit; that run alone gives the others again
    kept, again_cases = [0, 2], [1, 3]
    assert np.array_equal(ev.gains[20.0][kept], one.gains[20.0][kept])
    settings = {k: rerun[k] for k in ("settle", "record", "dt_ratio")}
    again = evaluate(m, replace(model_for("accurate", **settings), rerun_above=None), [20.0], eng)
    # (to 1e-5, not bit for bit: its orbit starts are solved, to their tolerance, from other first guesses)
    assert again.passes == 1 and np.allclose(again.gains[20.0][again_cases], ev.gains[20.0][again_cases],
                                             rtol=1e-5, atol=0)


@pytest.mark.lammps
def test_default_starts_on_the_orbit_the_pseudo_transient_rescue_finds_past_the_fold():
    """The same material with the pseudo-transient rescue: case 01's copy starts on the orbit past
    the fold (gain 0.4390 at 8 harmonics, the truth 0.4383), so one pass is enough, its estimate
    bounds the error and no case is run again (measured: error 1.0e-3, estimate 2.2e-3, 0.22 s
    CPU against 0.64 s with the re-run; what is left is the start's 8-harmonic truncation, 1.5e-3
    of the gain, which this orbit (multiplier 0.92) sheds slowly)."""
    from granwork.evaluation import evaluate, make_engine
    from granwork.system.material import from_dict
    from granwork.system.model import model_for
    data = reference("hb_fold_unfound_truth.json")
    m, truth = from_dict(data["material"]), np.array(data["truth"]["20.0"])
    ev = evaluate(m, model_for("accurate"), [20.0], make_engine("lammps"))
    err = float(np.max(np.abs(ev.gains[20.0] - truth) / np.maximum(truth, 0.1)))
    assert ev.passes == 1 and ev.start[20.0]["01"] == "orbit (restarted)"
    assert err <= 1.5e-3 and err <= ev.error_estimate[20.0] <= 10 * max(err, 1e-3)


def test_a_further_run_must_cut_the_transient_or_refine_the_step():
    """adaptive._worth_again: after a re-run at the finest step (MAX_DT_RATIO), a settle 0.03 time
    units longer (held2 #2's third run at omega 20, which gave its estimate again) is not run; one
    that cuts the modelled transient to MIN_TRANSIENT_CUT or less is, and so is a finer step."""
    from granwork import adaptive
    from granwork.system.material import from_dict
    from granwork.system.model import model_for
    m = from_dict(reference("hb_fold_unfound_truth.json")["material"])
    lin = adaptive.Linear({}, {}, {}, 0.5)
    fine = model_for("accurate", dt_ratio=adaptive.MAX_DT_RATIO, settle=21.86, record=2.0)
    current = fine.resolve(m.lattice)
    settle = current.record_start() * current.timestep(m.lattice)
    assert not adaptive._worth_again(m, current, replace(fine, settle=settle + 0.03), lin)
    enough = settle - math.log(adaptive.MIN_TRANSIENT_CUT) / (errors.DECAY_MARGIN * lin.rate)
    assert adaptive._worth_again(m, current, replace(fine, settle=enough + 0.01), lin)
    assert not adaptive._worth_again(m, current, replace(fine, settle=enough - 0.01), lin)
    coarse = model_for("accurate", settle=21.86, record=2.0)
    assert adaptive._worth_again(m, coarse.resolve(m.lattice), replace(coarse, dt_ratio=80.0), lin)


def _terms(**per_case):
    """One omega's ``adaptive.case_terms``: every term 0 but those given ([4] each)."""
    t = {k: np.zeros(4) for k in ("dev", "drift", "gap", "linear_part", "tail", "orbit_part")}
    t.update({k: np.asarray(v, float) for k, v in per_case.items()})
    t.update(settle=4.0, rate=0.5, omega=20.0, dt=0.01, corrected=True, scheme="second-order")
    return t


def test_only_the_cases_over_the_tolerance_are_run_again():
    """adaptive.rerun_cases: the cases whose own estimate exceeds the tolerance; all four where
    the kept ones together (each term's worst over them, summed) would exceed it, or where no case
    alone does (the frequency's estimate sums the worst of each term over different cases)."""
    from granwork import adaptive
    tol = 1e-3
    one = _terms(tail=[2e-2, 1e-5, 1e-5, 3e-3])
    assert adaptive.rerun_cases(one, tol).tolist() == [True, False, False, True]
    assert adaptive.group_estimate(one, np.array([False, True, True, False])) <= tol
    assert adaptive.group_estimate(one, np.ones(4, bool)) == pytest.approx(
        errors.md_estimate(0.0, 0.0, 4.0, 0.5, 20.0, 0.01, tail=2e-2))
    # cases 1 and 2 each under the tolerance, together over it (a tail in one, a drift in the other)
    drift = 0.6e-3 / errors.DRIFT_FACTOR
    apart = _terms(tail=[2e-2, 0.6e-3, 0.0, 0.0], drift=[0.0, 0.0, drift, 0.0])
    assert all(adaptive.group_estimate(apart, np.arange(4) == c) <= tol for c in (1, 2, 3))
    assert adaptive.group_estimate(apart, np.array([False, True, True, True])) > tol
    assert adaptive.rerun_cases(apart, tol).all()
    # no case alone over the tolerance, the frequency over it
    spread = _terms(tail=[0.6e-3, 0, 0, 0], drift=[0, drift, 0, 0])
    assert adaptive.group_estimate(spread, np.ones(4, bool)) > tol
    assert adaptive.rerun_cases(spread, tol).all()


def test_gain_parts_of_a_run_of_some_cases():
    """gain_parts(partial=True): the cases a re-run did not drive are nan, the others as read from a
    run of all four; without partial a missing case is an error naming it."""
    from granwork.measure import gains as gains_mod
    from granwork.system.drive import full_scene
    from granwork.system.state import Packing, Run, Trace
    from granwork.system.material import from_dict
    from granwork.system.model import model_for
    m = from_dict(reference("hb_fold_unfound_truth.json")["material"])
    model = model_for("accurate").resolve(m.lattice)
    rng = np.random.default_rng(3)
    scene = full_scene([20.0])
    traces = [Trace(x=rng.normal(size=(1, model.steps)), discrete=False) for _ in scene]
    packing = Packing(rng.normal(size=(m.n, 2)))
    whole = Run(packing, scene, [m.output_index], traces, model)
    some = Run(packing, scene[1::2], [m.output_index], traces[1::2], model)
    g_all = gains_mod.gain_parts(m, whole)[0][20.0]
    g_some = gains_mod.gain_parts(m, some, partial=True)[0][20.0]
    assert np.isnan(g_some[[0, 2]]).all() and np.array_equal(g_some[[1, 3]], g_all[[1, 3]])
    with pytest.raises(ValueError, match="case 00 at omega 20"):
        gains_mod.gain_parts(m, some)
