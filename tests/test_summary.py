"""granwork summary --json: contents, the knee, and a best material that re-evaluates to its record."""
import json
import subprocess
import sys

import pytest

from granwork import cli

ARGS = ["--engine", "linear", "--generations", "8", "--seed", "2", "--quiet"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    assert cli.main(["evolve", *ARGS, "--population", "10", "--out", str(d / "single")]) == 0
    assert cli.main(["evolve", *ARGS, "--population", "16", "--objectives", "nand@10,nand@20",
                     "--out", str(d / "poly")]) == 0
    assert cli.main(["evolve", *ARGS, "--population", "10", "--objectives", "xor", "--evolve",
                     "omega,phase,output", "--omega-range", "5,30", "--out", str(d / "free")]) == 0
    return d


def summary(capsys, folder, *extra):
    capsys.readouterr()
    assert cli.main(["summary", str(folder), "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out)


def evaluate(path, args):
    out = subprocess.run([sys.executable, "-m", "granwork.cli", "evaluate", str(path), "--json", *args],
                         capture_output=True, text=True, check=True).stdout
    return json.loads(out)


def test_single_objective_summary(runs, capsys, tmp_path):
    s = summary(capsys, runs / "single", "--best", str(tmp_path / "best.json"))
    assert s["generations_done"] == 8 and s["complete"] is True
    assert len(s["best_per_generation"]) == 9 and all(len(b) == 1 for b in s["best_per_generation"])
    best = [b[0] for b in s["best_per_generation"]]
    assert best == sorted(best, reverse=True)  # the best never gets worse under AFPO
    assert s["best"]["objectives"]["nand@10"] == best[-1]
    assert len(s["pareto_front"]) == 1 and s["knee"] is None
    assert s["evaluations"] >= 10 and s["failures"] == 0 and "cache_hits" in s
    rec = evaluate(tmp_path / "best.json", s["evaluate"][0]["args"])
    assert rec["fitness"] == s["best"]["objectives"]["nand@10"] == s["best_material"]["fitness"]
    assert rec["gains"] == s["best"]["gains"]["nand@10"]  # bit for bit


def test_polycomputation_knee_and_reevaluation(runs, capsys, tmp_path):
    s = summary(capsys, runs / "poly", "--best", str(tmp_path / "best.json"))
    front = s["pareto_front"]
    assert sum(m["knee"] for m in front) == 1
    knee = next(m for m in front if m["knee"])
    assert knee["id"] == s["knee"]["id"] == s["best"]["id"]
    vals = [list(m["objectives"].values()) for m in front]
    for a in vals:  # nobody on the front dominates another
        assert not any(b != a and b[0] <= a[0] and b[1] <= a[1] for b in vals)
    for item in s["evaluate"]:
        rec = evaluate(tmp_path / "best.json", item["args"])
        assert rec["fitness"] == s["best"]["objectives"][item["objective"]]


def test_evolved_drive_and_output_in_best_material(runs, capsys, tmp_path):
    s = summary(capsys, runs / "free", "--best", str(tmp_path / "best.json"))
    m = s["best_material"]
    assert {"omega", "phase", "output"} <= m.keys() and 5 <= m["omega"] <= 30
    assert s["objectives"] == ["xor@omega"]
    rec = evaluate(tmp_path / "best.json", s["evaluate"][0]["args"])
    assert rec["omega"] == m["omega"]
    # granwork evaluate scores NAND; the recorded XOR fitness comes from the same gains
    assert rec["gains"] == s["best"]["gains"]["xor@omega"]


def test_human_summary_and_errors(runs, capsys, tmp_path):
    assert cli.main(["summary", str(runs / "poly")]) == 0
    out = capsys.readouterr().out
    assert "Pareto front" in out and "<- knee" in out
    assert cli.main(["summary", str(tmp_path)]) == 2
    assert "no run.h5" in capsys.readouterr().err
