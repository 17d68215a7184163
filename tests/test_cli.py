"""The command line: output formats, bad input (one line, exit 2, no traceback, nothing written)."""
import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import DATA
from granwork.evaluation import evaluate, make_engine
from granwork.system.material import from_dict
from granwork.system.model import DEFAULT_FIDELITY, model_for
from granwork.measure.score import CASES


def granwork(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "granwork.cli", *args], capture_output=True, text=True, cwd=cwd)


def test_evaluate_json_line(tmp_path, best_seed1):
    f = tmp_path / "m.json"
    f.write_text(json.dumps(best_seed1))
    r = granwork("evaluate", str(f), "--json", "--fidelity", "published")
    assert r.returncode == 0, r.stderr
    rec = json.loads(r.stdout)
    assert set(rec) == {"status", "reason", "gains", "error_estimate", "fitness", "nandness", "omega", "seconds"}
    assert 0 < rec["error_estimate"] < 1  # the run's own bound on its error against converged MD
    assert rec["status"] == "ok" and rec["fitness"] == 0.15 and rec["omega"] == 10.0
    assert list(rec["gains"]) == ["00", "01", "10", "11"]
    assert rec["gains"]["00"] == pytest.approx(1.035506, abs=1e-6)


def test_batch_keeps_input_order():
    r = granwork("evaluate", "--batch", str(DATA / "reference_gains.json"), "--json", "--engine", "linear")
    assert r.returncode == 0, r.stderr
    lines = [json.loads(x) for x in r.stdout.splitlines()]
    ref = json.loads((DATA / "reference_gains.json").read_text())["materials"]
    assert len(lines) == len(ref)
    got = np.array([[x["gains"][c] for c in CASES] for x in lines])
    eng = make_engine("linear")
    own = np.array([evaluate(from_dict(m), model_for(DEFAULT_FIDELITY), [10.0], eng).gains[10.0] for m in ref])
    # every two materials differ (the closest pair, two seed-2 siblings, by 3e-4), so any
    # reordering breaks the exact equality below
    apart = np.abs(own[:, None] - own[None]).max(axis=-1) + np.eye(len(own))
    assert apart.min() > 1e-4
    np.testing.assert_array_equal(got, own)  # line i is material i
    # and material i is the published one: the linear engine is within 0.012 of the published
    # simulator on these (its time step and FFT estimator, not the order)
    assert np.abs(got - np.array([m["gains"]["10"] for m in ref])).max() < 0.02


@pytest.mark.parametrize("args, field", [
    (["--omega", "0"], "--omega"),
    (["--omega", "-1"], "--omega"),
    (["--omega", "2000"], "--omega"),  # above the Nyquist limit of dt = D/40
    (["--omega", "abc"], "--omega"),
    (["--amplitude", "0"], "--amplitude"),
    (["--amplitude", "nan"], "--amplitude"),
    (["--dt", "-0.1"], "--dt"),
    (["--steps", "0"], "--steps"),
    (["--fidelity", "best"], "--fidelity"),
])
def test_bad_options(tmp_path, best_seed1, args, field):
    f = tmp_path / "m.json"
    f.write_text(json.dumps(best_seed1))
    r = granwork("evaluate", str(f), *args)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and field in r.stderr
    assert r.stderr.count(field + ":") + r.stderr.count(field + " ") <= 1, r.stderr  # named once
    assert "Traceback" not in r.stderr and r.stdout == ""


@pytest.mark.parametrize("content, field", [
    ('{"stiffness": [5], "input1": 0, "input2": 1}', "stiffness"),
    ('{"stiffness": ' + json.dumps([5] * 30) + ', "input1": 3, "input2": 1}', "input1"),
    ('{"stiffness": ' + json.dumps([5] * 30) + ', "input1": 0, "input2": 1, "colour": 1}', "colour"),
    ("not json", "not valid JSON"),
    ("", "empty"),
])
def test_bad_material_files(tmp_path, content, field):
    f = tmp_path / "m.json"
    f.write_text(content)
    for cmd in (["evaluate", str(f)], ["render", str(f), "--out", str(tmp_path / "out")]):
        r = granwork(*cmd)
        assert r.returncode == 2 and field in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


def test_missing_file():
    r = granwork("evaluate", "/nonexistent/m.json")
    assert r.returncode == 2 and "no such file" in r.stderr
