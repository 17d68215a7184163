"""One gains path: every analysis reports the gains ``evaluate`` reports, at every fidelity and
with both engines (the default fidelity applies the linear time-step correction and a warm
start, which the analyses once skipped: `granwork response` reported G00 = 1.02529 against
evaluate's 1.02497 for the published seed-1 best material)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from granwork import cli
from granwork.analysis import modes, particle_map, robustness, sweep
from granwork.analysis.response import response
from granwork.evaluation import evaluate, evaluate_simultaneous, make_engine
from granwork.measure.score import CASES
from granwork.system.material import from_dict
from granwork.system.model import DEFAULT_FIDELITY, model_for

SAME = 1e-9
W = 10.0


@pytest.fixture(scope="module")
def best(best_seed1):
    return from_dict({k: best_seed1[k] for k in ("stiffness", "input1", "input2")})


@pytest.fixture(scope="module", params=["lammps-accurate", "lammps-published", "lammps-converged", "linear"])
def setup(request, best):
    engine_name, _, fidelity = request.param.partition("-")
    model = model_for(fidelity or DEFAULT_FIDELITY)
    engine = make_engine(engine_name)
    ev = evaluate(best, model, [W], engine=engine)
    assert ev.ok, ev.reason
    return engine, model, ev


def test_response_reports_evaluates_gains(best, setup):
    engine, model, ev = setup
    np.testing.assert_allclose(response(best, model, W, engine).gains, ev.gains[W], rtol=0, atol=SAME)


def test_sweep_reports_evaluates_gains(best, setup):
    engine, model, ev = setup
    np.testing.assert_allclose(sweep.sweep(best, model, [W], engine).gains[0], ev.gains[W], rtol=0, atol=SAME)


def test_map_reports_evaluates_gains_at_the_output(best, setup):
    engine, model, ev = setup
    pm = particle_map.particle_map(best, model, [W], engine)
    row = int(np.flatnonzero(pm.particles == best.output_index)[0])
    np.testing.assert_allclose(pm.gains[W][row], ev.gains[W], rtol=0, atol=SAME)


def test_robustness_noiseless_and_vanishing_noise_report_evaluates_gains(best, setup):
    engine, model, ev = setup
    rob = robustness.robustness(best, model, W, [400.0], 1, engine, seed=3)  # sigma ~ 1e-23
    np.testing.assert_allclose(rob.noiseless, ev.gains[W], rtol=0, atol=SAME)
    # the noisy trials go through the same path (estimator, correction) as the clean run
    np.testing.assert_allclose(rob.gains[0, 0], ev.gains[W], rtol=0, atol=SAME)


def test_modes_use_the_evaluated_packing(best, setup):
    engine, model, ev = setup
    sp = modes.modes(best, model, engine)
    np.testing.assert_allclose(sp.relaxed, ev.relaxed, rtol=0, atol=1e-12)


def test_simultaneous_close_to_separate_at_the_default_fidelity(best):
    """Was 7% off at omega 20: the warm start held the steady state of the first frequency only.
    On the sum of both steady states the summed drive settles like the separate ones; what is
    left is the contact nonlinearity and the estimator's leakage (measured 2e-3 here)."""
    model = model_for(DEFAULT_FIDELITY)
    eng = make_engine("lammps")
    sim = evaluate_simultaneous(best, model, [10.0, 20.0], eng)
    sep = evaluate(best, model, [10.0, 20.0], engine=eng)
    assert sim.ok and sep.ok
    worst = max(float(np.max(np.abs(sim.gains[w] - sep.gains[w]))) for w in (10.0, 20.0))
    assert worst < 1e-2
    assert worst > 1e-7  # two different runs, not one reported twice


def test_cli_response_and_evaluate_agree_at_the_default_fidelity(tmp_path, capsys, best):
    f = tmp_path / "best.json"
    f.write_text(json.dumps(best.to_dict()))
    assert cli.main(["evaluate", str(f), "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert cli.main(["response", str(f), "--json", "--no-figure", "--out", str(tmp_path / "r")]) == 0
    rec = json.loads(capsys.readouterr().out.splitlines()[-1])
    for c in CASES:
        assert rec["gains"][c] == pytest.approx(ev["gains"][c], abs=SAME)


def test_json_reports_the_md_gains_and_the_correction_apart(tmp_path, capsys, best):
    """The default fidelity adds the linear time-step correction to what MD shows: --json says both,
    and they add up to the reported gains; the published fidelity has no correction to report."""
    f = tmp_path / "best.json"
    f.write_text(json.dumps(best.to_dict()))
    assert cli.main(["evaluate", str(f), "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    for c in CASES:
        assert rec["md_gains"][c] + rec["correction"][c] == pytest.approx(rec["gains"][c], abs=1e-15)
    assert 1e-6 < max(abs(v) for v in rec["correction"].values()) < 1e-2
    assert cli.main(["evaluate", str(f), "--json", "--fidelity", "published"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert "correction" not in rec and "md_gains" not in rec
