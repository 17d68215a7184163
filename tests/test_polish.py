"""granwork polish: MD-checked gradient polish of real materials, its epigraph, its grid and its CLI."""
from __future__ import annotations

import json

import numpy as np
import pytest

from granwork import cli
from granwork.design import polish as P
from granwork.system.material import from_dict
from granwork.system.model import model_for
from granwork.measure.objectives import parse_objectives

SEED1 = "tests/data/single_nand_seed1.json"  # from the repository root, where these tests chdir


@pytest.fixture(scope="module")
def polished(best_seed1):
    """The best published seed-1 NAND (MD F = 0.15), polished briefly with the grid search."""
    m = from_dict(best_seed1)
    return P.polish(m, model_for(), parse_objectives("nand@10"), rounds=3, steps=5, grid=0.1)


def test_polish_improves_md_fitness(polished):
    before, after = polished.before["md"], polished.after["md"]
    assert before.key[0] == pytest.approx(0.15)
    assert after.key[0] < before.key[0]  # the published (rounded) F, scored by MD
    assert after.minimax.max() < before.minimax.max() - 0.01
    k = np.array(polished.material.stiffness)
    assert np.all((k >= 1) & (k <= 10))
    # the reported scores are MD's: rescore the result independently
    from granwork.evaluation import evaluate
    ev = evaluate(polished.material, model_for(), [10.0])
    np.testing.assert_allclose(ev.gains[10.0], after.gains[0], rtol=0, atol=1e-12)
    assert polished.md_runs >= 4  # the start, the split start and every round


def test_grid_result_is_on_the_grid_and_no_worse_than_rounding(polished):
    g = polished.grid
    k = np.array(g["material"].stiffness)
    np.testing.assert_array_equal(k, np.round(k, 1))
    assert g["after"]["md"].key <= g["rounded"]["md"].key


def test_epigraph_constraints_hold_at_a_round(best_seed1):
    m = from_dict(best_seed1)
    p = P._Problem(m, model_for(rounding=None), parse_objectives("nand@10,nand@20"))
    k0 = P._split_equal_neighbours(p, m.k)
    g0 = p.linear_gains(k0, False)[0]
    offset = np.random.default_rng(2).normal(scale=0.01, size=g0.shape)  # any offset: a shifted target
    k, t = P._round(p, k0, offset, trust=0.5, steps=30)
    assert np.all(np.abs(k - k0) <= 0.5 + 1e-12) and np.all((k >= 1) & (k <= 10))
    g = p.linear_gains(k, False)[0]
    err = np.abs(p.targets - g - offset)
    # |target - G - D| <= t for every objective and case, to SLSQP's constraint tolerance
    assert np.all(err <= t + 1e-5)
    assert t <= np.abs(p.targets - g0 - offset).max()


def test_snap():
    k = np.array([6.1000000000000005, 0.97, 10.04, 3.449999, 3.45001])
    np.testing.assert_array_equal(P.snap(k, 0.1), [6.1, 1.0, 10.0, 3.4, 3.5])
    np.testing.assert_array_equal(P.snap(np.array([1.2, 9.9]), 0.5), [1.0, 10.0])


@pytest.mark.parametrize("argv, field", [
    ([SEED1, "--objectives", "nandd@10"], "--objectives"),
    ([SEED1, "--objectives", "nand@10,nand@10"], "--objectives"),
    ([SEED1, "--engine", "linear"], "--engine"),
    ([SEED1, "--index", "50"], "--index"),
    ([SEED1, "--grid", "20"], "--grid"),
    ([SEED1, "--local", "--chains", "2"], "--chains"),
    ([SEED1, "--out", "/nonexistent/dir/x.json"], "--out"),
    ([SEED1, "--plot", "convergence.txt"], "--plot"),
    (["/nonexistent.json"], "/nonexistent.json"),
])
def test_bad_input_is_one_line_exit_2(argv, field, capsys, monkeypatch):
    from pathlib import Path
    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    assert cli.main(["polish", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("granwork: error: ") and field in err


@pytest.mark.parametrize("value", ["0", "65", "x"])
def test_chains_out_of_range_names_the_range(value, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["polish", SEED1, "--chains", value])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and err.count("\n") == 1
    assert f"--chains must be an integer in [1, 64], got '{value}'" in err


def test_cli_json_md_first_and_out(tmp_path, capsys, monkeypatch):
    from pathlib import Path
    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    out = tmp_path / "polished.json"
    png = tmp_path / "convergence.png"
    assert cli.main(["polish", SEED1, "--local", "--rounds", "1", "--iterations", "3", "--json", "--out", str(out),
                     "--plot", str(png)]) == 0
    assert png.stat().st_size > 1000  # the convergence figure
    d = json.loads(capsys.readouterr().out)
    assert list(d)[:2] == ["md", "linear"]
    assert set(d["md"]) == {"before", "after"} and d["md"]["before"]["objectives"]["nand@10"]["F"] == 0.15
    written = json.loads(out.read_text())
    m = from_dict(written)  # a valid material file
    assert written["fitness"] == d["md"]["after"]["F"] and list(m.stiffness) == d["material"]["stiffness"]
    # it carries the model MD scored it with: evaluate reproduces the polish's MD F
    assert written["model"]["engine"] == "lammps" and m.scoring is not None
    assert cli.main(["evaluate", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[0])["fitness"] == written["fitness"]


def test_cli_default_is_the_multistart_search(capsys, monkeypatch):
    # the single local descent stops in the minimax corner (published seed 1 for NAND at 10 and 20:
    # MD F 0.42, against 0.04-0.12 from the multistart): the command's default is the search
    from pathlib import Path
    from granwork.commands import polish as command
    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    monkeypatch.setattr(command, "_cores", lambda: 2)
    assert cli.main(["polish", SEED1, "--max-seconds", "3", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["trace"] and d["trace"][0]["kind"] == "material"
    assert d["md"]["after"]["F"] <= d["md"]["before"]["F"]
    assert [c["chain"] for c in d["chains"]] == [0, 1]  # two independent chains by default


def test_human_output_names_each_chain():
    import io
    from granwork.commands import polish as cmd
    ok = {"status": "ok", "F": 0.1, "objectives": {"nand@10": {"F": 0.1, "minimax": 0.1}}}
    summary = {"md": {"before": ok, "after": ok}, "linear": {"before": ok, "after": ok}, "seconds": 1.0,
               "md_runs": 3, "linear_runs": 9,
               "chains": [{"chain": 0, "best_F": 0.12, "best": 0.1181, "descents": 204},
                          {"chain": 1, "best_F": 0.02, "best": 0.0196, "descents": 150}]}
    out = io.StringIO()
    cmd._print_human(summary, ["nand@10"], out)
    assert "chains 0: F=0.12 (0.1181) after 204 descents, 1: F=0.02 (0.0196) after 150 descents" in out.getvalue()
    summary["chains"][1] = {"chain": 1, "seed": [3, 1], "failed": "left out: MemoryError: "}
    out = io.StringIO()
    cmd._print_human(summary, ["nand@10"], out)
    assert "chains 0: F=0.12 (0.1181) after 204 descents, 1: left out: MemoryError: " in out.getvalue()


@pytest.mark.parametrize("argv, want", [
    ([], {"least_squares": None, "stall": None, "hops": None, "untie": None, "hop_kind": None}),  # the function's defaults: the search as before
    (["--least-squares", "50", "--stall", "30", "--hops", "2000"], {"least_squares": 50, "stall": 30, "hops": 2000}),
    (["--untie"], {"untie": True}),
    (["--hop-kind", "split"], {"hop_kind": "split"}),
    (["--chains", "3"], {"chains": 3}),
    ([], {"chains": 2}),  # the command's default: two independent chains
    (["under mpiexec"], {"chains": 1}),
    (["on one core"], {"chains": 1}),
])
def test_cli_search_options_reach_the_multistart(argv, want, capsys, monkeypatch):
    from pathlib import Path
    from granwork.design import multistart as MS
    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    if argv == ["under mpiexec"]:  # a chain's spawned process dies in MPI_Init there: one chain
        monkeypatch.setenv("PMI_SIZE", "1")
        argv = []
    from granwork.commands import polish as command
    monkeypatch.setattr(command, "_cores", lambda: 2)  # the machine the default was measured on
    if argv == ["on one core"]:  # a second chain would only halve the first's time
        monkeypatch.setattr(command, "_cores", lambda: 1)
        argv = []
    seen = {}
    real = MS.polish_multistart

    def spy(*a, **kw):
        seen.update(kw)
        return real(*a, **{**kw, "hops": 0, "starts": 1, "rounds": 0})  # the options, not the search, are tested
    monkeypatch.setattr(MS, "polish_multistart", spy)
    assert cli.main(["polish", SEED1, "--max-seconds", "5", "--json", *argv]) == 0
    assert {key: seen.get(key) for key in want} == want


def test_more_chains_under_mpiexec_is_a_one_line_error(capsys, monkeypatch):
    from pathlib import Path
    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    monkeypatch.setenv("PMI_SIZE", "1")
    assert cli.main(["polish", SEED1, "--chains", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--chains: must be 1 under mpiexec" in err
