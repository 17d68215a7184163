"""Gradient design (granwork.design.multistart, tolerance; granwork.evolution.memetic), LAMMPS-free:
the checking engine handed to the polish is the linear engine (the same engine contract as MD)."""
from __future__ import annotations

import numpy as np
import pytest

from granwork import cli
from granwork.design import multistart as MS
from granwork.design import tolerance as T
from granwork.design.polish import _Problem
from granwork.evolution import memetic
from granwork.errors import InputError
from granwork.linear.engine import LinearEngine
from granwork.measure.objectives import parse_objectives
from granwork.system.material import from_dict
from granwork.system.model import model_for


@pytest.fixture(scope="module")
def material(best_seed1):
    return from_dict(best_seed1)


def _problem(m, objectives="nand@10,nand@20"):
    return _Problem(m, model_for(), parse_objectives(objectives), LinearEngine(), LinearEngine())


def test_sample_jacobian_matches_finite_differences(material):
    p = _problem(material)
    rng = np.random.default_rng(4)
    k = np.clip(material.k + rng.normal(0, 0.3, 30), 1, 10)
    k[3] = 10.0  # a coordinate the clip holds in some samples
    deltas = MS.perturbation_samples(30, 0.05, 3, rng)
    off = rng.normal(0, 0.01, (2, 4))
    r, J = MS.sample_errors(p, k, deltas, off)
    h = 1e-6
    for i in (0, 3, 17):
        e = np.zeros(30)
        e[i] = h
        fd = (MS.sample_errors(p, k + e, deltas, off, False)[0] - MS.sample_errors(p, k - e, deltas, off, False)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, :, i], fd, rtol=1e-4, atol=1e-6)
    # V is the mean over samples of the worst residual, computed independently
    direct = np.mean([np.abs(p.targets - p.linear_gains(np.clip(k + d, 1, 10), False)[0] - off).max() for d in deltas])
    assert MS.value(p, k, deltas, off) == pytest.approx(direct, rel=1e-12)


@pytest.mark.parametrize("robust", [False, True])
def test_descend_lowers_v_inside_the_box(material, robust):
    p = _problem(material)
    n = 30
    deltas = MS.perturbation_samples(n, 0.05, 4, np.random.default_rng(1)) if robust else np.zeros((1, n))
    off = np.zeros((2, 4))
    k0 = np.random.default_rng(2).uniform(1, 10, n)
    lo, hi = np.maximum(1, k0 - 0.5), np.minimum(10, k0 + 0.5)
    trace = []
    k, v = MS.descend(p, k0, deltas, off, lo, hi, 40, trace)
    assert np.all(k >= lo) and np.all(k <= hi)
    v0 = MS.value(p, k0, deltas, off)
    assert v < v0 - 0.05  # a random start is far from a corner: the first steps pay
    assert v == pytest.approx(MS.value(p, k, deltas, off))
    assert all(b <= a + 1e-15 for a, b in zip(trace, trace[1:]))  # the kept point never gets worse


def test_descend_abandons_above_the_limit_after_j_iterations(material):
    """``abandon = (j, limit)``: a descent still above ``limit`` after ``j`` iterations stops there,
    at the point a descent of ``j`` steps reaches; below the limit it runs on unchanged."""
    p = _problem(material)
    z, off = np.zeros((1, 30)), np.zeros((2, 4))
    box = np.ones(30), np.full(30, 10.0)
    k0 = np.random.default_rng(5).uniform(1, 10, 30)
    short, full, never = [], [], []
    k3, v3 = MS.descend(p, k0, z, off, *box, 300, short, abandon=(3, 0.0))  # every V is above 0
    assert len(short) == 3
    k_ref, v_ref = MS.descend(p, k0, z, off, *box, 3)
    np.testing.assert_array_equal(k3, k_ref)
    assert v3 == v_ref
    k_full, v_full = MS.descend(p, k0, z, off, *box, 300, full)
    k_nev, v_nev = MS.descend(p, k0, z, off, *box, 300, never, abandon=(3, 10.0))  # never above 10
    assert never == full and v_nev == v_full and len(full) > 3


def test_multistart_abandons_hops_only_and_guard_reaches_the_descents(material, monkeypatch):
    """``abandon``: the search gives up a restart still above ABANDON[1] x the best V after ABANDON[0]
    iterations (default: every descent to its end); the starts always descend fully. ``guard``
    hands every descent the opening penalty."""
    objs = parse_objectives("nand@10,nand@20")
    runs = {}
    for ab in (False, True):
        runs[ab] = MS.polish_multistart(material, model_for(), objs, starts=2, hops=12, seed=3,
                                        md_engine=LinearEngine(), max_seconds=60, abandon=ab)
    old, new = runs[False].trace, runs[True].trace
    assert [r["iterations"] for r in old[:2]] == [r["iterations"] for r in new[:2]]  # the starts
    assert new[-1]["iterations"] < old[-1]["iterations"]  # hops far above the best stopped early
    assert runs[True].after["md"].key <= runs[True].before["md"].key
    seen = []
    real = MS.descend

    def spy(*a, **kw):
        seen.append((kw.get("penalty"), kw.get("abandon")))
        return real(*a, **kw)
    monkeypatch.setattr(MS, "descend", spy)
    MS.polish_multistart(material, model_for(), objs, starts=1, hops=2, seed=3, md_engine=LinearEngine(),
                         max_seconds=60, guard=True, abandon=True, rounds=0)
    assert len(seen) == 3 and all(pen is not None for pen, _ in seen)
    assert seen[0][1] is None and all(ab is not None for _, ab in seen[1:])  # the start is not abandoned


def test_least_squares_stage_lowers_the_squares_inside_the_box(material):
    p = _problem(material)
    z, off = np.zeros((1, 30)), np.zeros((2, 4))
    k0 = np.random.default_rng(6).uniform(1, 10, 30)
    k0[4] = 10.0  # on the bound: least_squares needs a strictly feasible start, the stage moves it in
    lo, hi = np.ones(30), np.full(30, 10.0)
    k = MS.least_squares_stage(p, k0, z, off, lo, hi, 20)
    assert np.all(k >= 1) and np.all(k <= 10)
    sq = lambda x: float(np.sum(MS.sample_errors(p, x, z, off, False)[0] ** 2))
    assert sq(k) < 0.8 * sq(k0)


def test_stall_restarts_the_chain_and_keeps_the_best(material):
    """``stall = N``: after N hops without an MD-confirmed gain of STALL_GAIN the chain starts again
    from a fresh random point; the search's best never gets worse (it is kept across chains)."""
    objs = parse_objectives("nand@10,nand@20")
    kw = dict(starts=2, hops=14, seed=3, md_engine=LinearEngine(), max_seconds=60, rounds=0)
    plain = MS.polish_multistart(material, model_for(), objs, **kw)
    res = MS.polish_multistart(material, model_for(), objs, stall=2, least_squares=10, **kw)
    assert "restart" not in [r["kind"] for r in plain.trace]
    kinds = [r["kind"] for r in res.trace]
    assert kinds.count("restart") >= 2 and kinds[:2] == ["material", "random"]
    bests = [r["best"] for r in res.trace]
    assert all(b <= a for a, b in zip(bests, bests[1:]))
    assert res.after["md"].key <= res.before["md"].key



@pytest.mark.subprocess
def test_chains_run_independent_searches_and_refine_the_best(material):
    """``chains = 2``: chain 0 is the one-chain search of the same seed (the same descents and best),
    chain 1 another (its own generator, in a child process); the result is the better chain's,
    refined, and the runs of both are counted; the same seed gives the same result again."""
    objs = parse_objectives("nand@10,nand@20")
    kw = dict(starts=2, hops=6, seed=3, md_engine=LinearEngine(), max_seconds=120, rounds=0)
    one = MS.polish_multistart(material, model_for(), objs, **kw)
    two = MS.polish_multistart(material, model_for(), objs, chains=2, **kw)
    again = MS.polish_multistart(material, model_for(), objs, chains=2, **kw)
    assert [c["chain"] for c in two.chains] == [0, 1] and two.chains[1]["seed"] == [3, 1]
    c0, c1 = two.chains
    assert c0["descents"] == len(one.trace) == 8 and c1["descents"] == 8
    assert c0["best"] == one.trace[-1]["best"] and c0["md_runs"] == one.md_runs - 2  # less the start and refine-start
    assert c1["best"] != c0["best"]  # another chain, not a copy
    assert two.after["md"].key == min((c0["best_F"], c0["best"]), (c1["best_F"], c1["best"]))
    assert two.md_runs == one.md_runs + c1["md_runs"]  # the start, both chains, the refinement's start
    winner = 0 if (c0["best_F"], c0["best"]) <= (c1["best_F"], c1["best"]) else 1
    assert all(r["chain"] == winner for r in two.improvements)
    assert two.after["md"].key == again.after["md"].key and list(two.material.k) == list(again.material.k)
    with pytest.raises(ValueError, match="chains"):
        MS.polish_multistart(material, model_for(), objs, chains=0, **kw)


@pytest.mark.subprocess
def test_a_chain_whose_process_fails_is_left_out(material):
    """A chain that cannot run in its process (here its job cannot be sent: an engine holding a
    lambda) is left out with its reason; the result is chain 0's, the one-chain search's."""
    objs = parse_objectives("nand@10,nand@20")
    eng = LinearEngine()
    eng.hook = lambda: None  # not picklable
    kw = dict(starts=2, hops=2, seed=3, max_seconds=120, rounds=0)
    one = MS.polish_multistart(material, model_for(), objs, md_engine=LinearEngine(), **kw)
    two = MS.polish_multistart(material, model_for(), objs, md_engine=eng, chains=2, **kw)
    assert "failed" not in two.chains[0] and two.chains[1]["failed"]
    assert len(two.chains[1]["failed"].splitlines()) == 1
    assert two.after["md"].key == one.after["md"].key and list(two.material.k) == list(one.material.k)


def test_starts_and_hops_are_seeded_and_in_bounds(material):
    a = MS.make_starts(material.k, 5, np.random.default_rng(3))
    b = MS.make_starts(material.k, 5, np.random.default_rng(3))
    assert [kind for kind, _ in a] == ["material"] + ["random"] * 4
    for (_, x), (_, y) in zip(a, b):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a[0][1], material.k)
    h = np.array([MS.hop(material.k, 1.0, np.random.default_rng(s)) for s in range(50)])
    assert h.min() >= 1 and h.max() <= 10
    assert 0.3 < np.std(h - material.k) < 2.5  # scales between 0.5 and 2


def test_redraw_hop_moves_a_few_disks_within_the_box():
    k = np.full(30, 5.0)
    for s in range(40):
        h = MS.redraw_hop(k, np.random.default_rng(s))
        moved = np.flatnonzero(h != k)
        assert 1 <= len(moved) <= MS.REDRAW[1] and h.min() >= 1 and h.max() <= 10
    np.testing.assert_array_equal(MS.redraw_hop(k, np.random.default_rng(4)), MS.redraw_hop(k, np.random.default_rng(4)))


def test_split_hop_redraws_at_most_half_of_the_disks_tied_at_the_bound():
    k = np.full(30, 3.0)
    top = [0, 1, 2, 6, 7, 8, 12, 13]  # a tied group of eight at the bound
    k[top] = 10.0
    for s in range(40):
        h = MS.split_hop(k, 1.0, np.random.default_rng(s))
        moved = np.flatnonzero(h != k)
        assert set(moved) <= set(top) and 1 <= len(moved) <= 4  # only tied disks, never the whole group
        assert h.min() >= 1 and h.max() <= 10
    # fewer than two disks at the bound: the default hop (the same draws)
    one = np.full(30, 3.0)
    one[5] = 10.0
    np.testing.assert_array_equal(MS.split_hop(one, 1.0, np.random.default_rng(9)),
                                  MS.hop(one, 1.0, np.random.default_rng(9)))


def test_hop_kind_alternates_with_the_default_hop(material):
    """``hop_kind``: the 2nd, 4th, ... hop is the other kind; the default is every hop perturbed (the
    trace's kinds), and an unknown kind is refused."""
    objs = parse_objectives("nand@10,nand@20")
    kw = dict(starts=2, hops=6, seed=3, md_engine=LinearEngine(), max_seconds=60, rounds=0)
    plain = MS.polish_multistart(material, model_for(), objs, **kw)
    assert [r["kind"] for r in plain.trace[2:]] == ["hop"] * 6
    res = MS.polish_multistart(material, model_for(), objs, hop_kind="redraw", **kw)
    assert [r["kind"] for r in res.trace[2:]] == ["hop", "redraw"] * 3
    assert res.after["md"].key <= res.before["md"].key
    with pytest.raises(ValueError, match="hop_kind"):
        MS.polish_multistart(material, model_for(), objs, hop_kind="jump", **kw)


@pytest.mark.parametrize("n", [2, 30, 500])
def test_untied_bounds_keep_every_pair_distinct(n):
    lo, hi = MS.untied_bounds(n)
    both = np.concatenate([lo, hi])
    assert len(np.unique(both)) == 2 * n  # no disk's bound equals another disk's (or its own other) bound
    assert lo.min() == 1 and hi.max() == 10 and np.all(lo < hi)


def test_untie_search_keeps_every_disk_distinct_and_in_its_bounds(material):
    """With ``untie`` the descents push disks to their own bounds: no two disks end exactly equal
    (the search's default box lets them tie at 1 or 10), and every clip of the search is the untied box."""
    objs = parse_objectives("nand@10,nand@20")
    res = MS.polish_multistart(material, model_for(), objs, starts=2, hops=6, seed=2, untie=True,
                               md_engine=LinearEngine(), max_seconds=60, rounds=2)
    k = np.asarray(res.material.k)
    lo, hi = MS.untied_bounds(len(k))
    assert np.all(k >= lo) and np.all(k <= hi)
    assert len(np.unique(k)) == len(k)
    h = np.array([MS.hop(np.full(30, 10.0), 3.0, np.random.default_rng(s), lo, hi) for s in range(20)])
    assert np.all(h >= lo) and np.all(h <= hi)
    starts = MS.make_starts(material.k, 20, np.random.default_rng(0), lo, hi)
    assert all(np.all(x >= lo) and np.all(x <= hi) for _, x in starts[1:])


def test_multistart_improves_polycomputation_and_never_reports_worse(material):
    objs = parse_objectives("nand@10,nand@20")
    res = MS.polish_multistart(material, model_for(), objs, starts=2, hops=15, seed=1, grid=0.1,
                               md_engine=LinearEngine(), max_seconds=60)
    before, after = res.before["md"], res.after["md"]
    assert before.key[0] > 0.5  # the single-NAND best is no gate at omega 20
    assert after.key < before.key and after.key[0] < 0.3
    # the reported result is what the checking engine gives for the written material
    p = _problem(res.material)
    np.testing.assert_allclose(p.linear_gains(res.material.k, False)[0], after.gains, atol=1e-12)
    bests = [r["best"] for r in res.trace]
    assert all(b <= a for a, b in zip(bests, bests[1:]))
    g = np.array(res.grid["material"].stiffness)
    np.testing.assert_array_equal(g, np.round(g, 1))
    assert res.linear_runs > res.md_runs > 0


def test_robust_polish_lowers_the_sample_average(material):
    objs = parse_objectives("nand@10")
    res = MS.polish_multistart(material, model_for(), objs, starts=1, hops=3, seed=2, robust=0.05, samples=4,
                               md_engine=LinearEngine(), max_seconds=60)
    assert res.robust["after"] < res.robust["before"]
    # V after, recomputed on the same samples (drawn first from the seed)
    deltas = MS.perturbation_samples(30, 0.05, 4, np.random.default_rng(2))
    p = _problem(res.material, "nand@10")
    assert MS.value(p, res.material.k, deltas, np.zeros((1, 4))) == pytest.approx(res.robust["after"], abs=1e-9)


def test_polish_linear_writes_back_on_the_grid(material):
    objs = parse_objectives("nand@10")
    m, evals, v = MS.polish_linear(material, model_for(), objs, iterations=30, grid=0.1,
                                   hops=2, rng=np.random.default_rng(0))
    k = np.array(m.stiffness)
    np.testing.assert_array_equal(k, np.round(k, 1))
    p = _problem(m, "nand@10")
    assert v == pytest.approx(np.abs(p.targets - p.linear_gains(k, False)[0]).max())
    p0 = _problem(material, "nand@10")
    assert v < np.abs(p0.targets - p0.linear_gains(material.k, False)[0]).max()
    assert evals > 30


def test_tolerance_samples_and_quantiles(material):
    a = T.samples(30, 0.05, 7, seed=3)
    np.testing.assert_array_equal(a, T.samples(30, 0.05, 7, seed=3))
    assert not np.array_equal(a, T.samples(30, 0.02, 7, seed=3))
    objs = parse_objectives("nand@10")
    res = T.tolerance(material, model_for(), objs, [0.05, 1.0], trials=40, seed=3, md_check=0)
    assert res["nominal"]["md"] is None and res["nominal"]["linear"] == pytest.approx(0.15, abs=0.011)
    small, large = res["sigmas"]
    for row in res["sigmas"]:
        f = np.array(row["F"])
        assert row["quantiles"]["0.5"] == pytest.approx(np.median(f))
        assert row["quantiles"]["0"] <= row["quantiles"]["0.9"] <= row["quantiles"]["1"]
    assert large["mean"] > small["mean"]  # stiffness errors of 1 wreck the gate


def test_polish_table_checked():
    assert memetic.check_table({"every": 3, "grid": 0}) == {"every": 3, "grid": 0.0}
    for bad, key in (({"evry": 3}, "polish.evry"), ({"every": 0}, "polish.every"),
                     ({"which": "all"}, "polish.which"), ({"grid": 20}, "polish.grid"),
                     ({"hops": True}, "polish.hops")):
        with pytest.raises(InputError) as err:
            memetic.check_table(bad)
        assert err.value.field == key


def test_choose_best_of_each_clade():
    class Ind:
        def __init__(self, id, clade, f):
            self.id, self.clade, self.raw = id, clade, np.array([f])
    pop = [Ind(0, 0, 0.3), Ind(1, 0, 0.1), Ind(2, 2, 0.2), Ind(3, 3, 0.1), Ind(4, 3, 0.05)]
    assert [i.id for i in memetic.choose(pop, 2, "clades")] == [4, 1]
    assert [i.id for i in memetic.choose(pop, 3, "clades")] == [4, 1, 2]
    assert [i.id for i in memetic.choose(pop, 3, "best")] == [4, 1, 3]


@pytest.mark.subprocess
def test_memetic_run_counts_the_polish_and_is_reproducible(tmp_path):
    import h5py
    toml = tmp_path / "m.toml"
    toml.write_text('population = 8\ngenerations = 4\nobjectives = ["nand@10"]\nengine = "linear"\n'
                    '[polish]\nevery = 2\ncount = 2\niterations = 20\n')
    for out in ("a", "b"):
        assert cli.main(["evolve", str(toml), "--out", str(tmp_path / out), "--quiet"]) == 0
    with h5py.File(tmp_path / "a" / "run.h5") as fa, h5py.File(tmp_path / "b" / "run.h5") as fb:
        pe = fa["observables/polish_evaluations/value"][...]
        assert pe[0] == 0 and pe[1] == 0 and pe[2] > 0 and pe[3] == pe[2] and pe[4] > pe[3]
        counts = fa["generations/count"][...]
        assert counts[0] == 8 and counts[1] == 16 and 16 < counts[2] <= 18  # the polished children
        np.testing.assert_array_equal(fa["individuals/stiffness"][...], fb["individuals/stiffness"][...])
        np.testing.assert_array_equal(pe, fb["observables/polish_evaluations/value"][...])


@pytest.mark.parametrize("argv, field", [
    (["polish", "tests/data/single_nand_seed1.json", "--samples", "4"], "--samples"),
    (["tolerance", "tests/data/single_nand_seed1.json", "--sigma", "0,1"], "--sigma"),
    (["tolerance", "tests/data/single_nand_seed1.json", "--sigma", "0.05", "--plot", "x.txt"], "--plot"),
    (["polish", "tests/data/single_nand_seed1.json", "--objectives", "nand@10,nand@20", "--ports", "0"], "--ports"),
    (["polish", "tests/data/single_nand_seed1.json", "--objectives", "nand@10,nand@20", "--ports", "400"], "--ports"),
    (["polish", "tests/data/single_nand_seed1.json", "--local", "--starts", "2"], "--starts"),
    (["polish", "tests/data/single_nand_seed1.json", "--local", "--ports", "2"], "--ports"),
    (["polish", "tests/data/single_nand_seed1.json", "--iterations", "3"], "--iterations"),
    (["polish", "tests/data/single_nand_seed1.json", "--local", "--guard"], "--guard"),
    (["polish", "tests/data/single_nand_seed1.json", "--local", "--abandon"], "--abandon"),
])
def test_bad_input_is_one_line_exit_2(argv, field, capsys, monkeypatch):
    from pathlib import Path
    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    try:
        rc = cli.main(argv)
    except SystemExit as stop:  # argparse's own (type) errors exit through the parser
        rc = stop.code
    assert rc == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and field in err


def test_tolerance_command_json_and_figure(tmp_path, capsys, monkeypatch):
    import json
    from pathlib import Path
    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    png = tmp_path / "tol.png"
    assert cli.main(["tolerance", "tests/data/single_nand_seed1.json", "--sigma", "0.02,0.05", "--trials", "6",
                     "--md-check", "0", "--seed", "4", "--plot", str(png), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["engine"] == "linear" and [r["sigma"] for r in res["sigmas"]] == [0.02, 0.05]
    assert all(len(r["F"]) == 6 for r in res["sigmas"])
    assert png.stat().st_size > 1000


def test_polish_convergence_figure(material, tmp_path):
    from granwork.commands.polish import _summary
    from granwork.figures import design as D
    res = MS.polish_multistart(material, model_for(), parse_objectives("nand@10"), starts=2, hops=2, seed=0,
                               md_engine=LinearEngine(), max_seconds=30)
    summary = _summary(res, ["nand@10"]) | {"trace": res.trace}
    D.save(D.polish_convergence(summary), tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 1000


def test_polish_options_reach_the_experiment(tmp_path):
    import argparse
    from granwork.commands import evolve as evolve_cmd
    from granwork.evolution.experiment import builtin
    p = argparse.ArgumentParser()
    evolve_cmd.add_parser(p.add_subparsers())
    args = p.parse_args(["evolve", str(builtin("single_nand_gradient")), "--polish-every", "3",
                         "--polish-grid", "0.1", "--polish-which", "best"])
    exp = evolve_cmd._experiment(args)
    assert exp.polish["every"] == 3 and exp.polish["grid"] == 0.1 and exp.polish["which"] == "best"
    assert exp.polish["count"] == 3  # the file's
    args = p.parse_args(["evolve", str(builtin("single_nand_gradient")), "--polish-which", "all"])
    with pytest.raises(InputError) as err:
        evolve_cmd._experiment(args)
    assert err.value.field == "--polish-which"


def test_final_polish_keys_checked():
    got = memetic.check_table({"final": 2, "final_seconds": 30, "final_starts": 2, "final_hops": 0})
    assert got == {"final": 2, "final_seconds": 30.0, "final_starts": 2, "final_hops": 0}
    for bad, key in (({"final": -1}, "polish.final"), ({"final_seconds": 0}, "polish.final_seconds"),
                     ({"final_starts": 0}, "polish.final_starts"), ({"final_hops": 1.5}, "polish.final_hops")):
        with pytest.raises(InputError) as err:
            memetic.check_table(bad)
        assert err.value.field == key


@pytest.mark.subprocess
@pytest.mark.lammps
def test_final_polish_joins_the_last_generation_scored_by_md(tmp_path):
    """[polish] final: the last generation gets the MD-checked multistart polish of the best member,
    scored by MD (engine auto), counted, and never worse than the member it came from."""
    import json
    toml = tmp_path / "m.toml"
    toml.write_text('population = 6\ngenerations = 2\nobjectives = ["nand@10"]\nengine = "auto"\n'
                    '[selection]\nfitness = "unrounded"\n'
                    '[polish]\nevery = 100\nfinal = 1\nfinal_starts = 2\nfinal_hops = 1\nfinal_seconds = 600\n')
    for out in ("a", "b"):
        assert cli.main(["evolve", str(toml), "--out", str(tmp_path / out), "--quiet"]) == 0
    gens = [[json.loads(line) for line in (tmp_path / out / "journal.jsonl").read_text().splitlines()]
            for out in ("a", "b")]
    last, before = gens[0][-1], gens[0][-2]
    assert "polish_md_evaluations" not in before and last["polish_md_evaluations"] >= 2
    assert last["polish_evaluations"] > 0
    survivors = {r["id"]: r for r in before["pool"] if r["selected"]}
    polished = max(last["pool"], key=lambda r: r["id"])  # made after the offspring and the newcomer
    parent = survivors[polished["parent"]]
    assert polished["evaluated"] and polished["engine"] == "lammps" and polished["clade"] == parent["clade"]
    assert polished["material"]["stiffness"] != parent["material"]["stiffness"]
    # the polish reports the best MD saw, the member itself included (parent scored by MD here only
    # if auto confirmed it: compare on the unrounded worst error MD gives both)
    from granwork.system.material import from_dict
    from granwork.evaluation import evaluate
    from granwork.system.model import model_for
    from granwork.measure.score import GATES
    def md_err(mat):
        m = from_dict(mat | {"rows": 5, "cols": 6})
        g = evaluate(m, model_for(), [10.0]).gains[10.0]
        return float(np.max(np.abs(np.array(GATES["nand"]) - g)))
    assert md_err(polished["material"]) < md_err(parent["material"])
    assert gens[0][-1]["pool"] == gens[1][-1]["pool"] or all(  # reproducible (times aside)
        {k: v for k, v in a.items() if k != "seconds"} == {k: v for k, v in b.items() if k != "seconds"}
        for a, b in zip(gens[0][-1]["pool"], gens[1][-1]["pool"]))


def test_max_error_estimate_checked():
    from granwork.evolution.experiment import from_dict as exp_from_dict
    base = {"name": "x", "objectives": ["nand@10"]}
    assert exp_from_dict(base | {"selection": {"max_error_estimate": 0.02}}).max_error_estimate() == 0.02
    assert exp_from_dict(base).max_error_estimate() is None
    for bad in (0, -1, "a", True, 11):
        with pytest.raises(InputError) as err:
            exp_from_dict(base | {"selection": {"max_error_estimate": bad}})
        assert err.value.field == "selection.max_error_estimate"


@pytest.mark.subprocess
def test_max_error_estimate_refuses_doubtful_candidates(tmp_path):
    """A candidate whose error estimate is above the limit gets a failure's objectives (its gains
    and estimate stay in the record); below it, the objectives are the gate's."""
    import json
    from granwork.measure.score import WORST
    toml = tmp_path / "m.toml"
    toml.write_text('population = 12\ngenerations = 1\nobjectives = ["nand@20"]\nengine = "linear"\n'
                    '[selection]\nmax_error_estimate = 0.02\n')
    assert cli.main(["evolve", str(toml), "--out", str(tmp_path / "r"), "--quiet"]) == 0
    rows = [r for line in (tmp_path / "r" / "journal.jsonl").read_text().splitlines()
            for r in json.loads(line)["pool"] if r["evaluated"]]
    refused = [r for r in rows if r["error_estimate"] > 0.02]
    kept = [r for r in rows if r["error_estimate"] <= 0.02]
    assert refused and kept  # random materials at omega 20: some open contacts, some do not
    assert all(r["objectives"] == [WORST] and r["status"] == "ok" and r["gains"][0][0] is not None for r in refused)
    assert all(r["objectives"][0] < WORST for r in kept)
    last = json.loads((tmp_path / "r" / "journal.jsonl").read_text().splitlines()[-1])["pool"]
    good = [r for r in last if r["error_estimate"] <= 0.02]
    survivors = [r for r in last if r["selected"]]
    # selection keeps the trusted ones first (the age-fitness front may keep a refused newcomer)
    assert sum(r["error_estimate"] <= 0.02 for r in survivors) >= min(len(good), 12) - 1
