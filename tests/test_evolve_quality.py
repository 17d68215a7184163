"""The [selection] option of an experiment: parsed and checked, recorded, and what it changes.

``fitness = "rounded"`` (default) is the published rule and must reproduce the runs made before the
option existed; ``tiebreak`` and ``unrounded`` select on the unrounded F while the recorded
objectives stay the published rounded F.
"""
import json

import h5py
import numpy as np
import pytest

from granwork import cli
from granwork.errors import InputError
from granwork.evolution.experiment import Experiment, from_dict
from granwork.evolution.runstore import Run
from granwork.measure.score import gate_fitness

SMALL = ["--engine", "linear", "--population", "10", "--generations", "15", "--seed", "2", "--quiet"]


def _toml(tmp_path, fitness=None, fill=None):
    text = 'name = "q"\n'
    if fitness is not None or fill is not None:
        text += "[selection]\n"
    if fitness is not None:
        text += f'fitness = "{fitness}"\n'
    if fill is not None:
        text += f'fill = "{fill}"\n'
    p = tmp_path / f"q-{fitness}-{fill}.toml"
    p.write_text(text)
    return p


def _run(tmp_path, fitness, tag, fill=None):
    out = tmp_path / tag
    assert cli.main(["evolve", str(_toml(tmp_path, fitness, fill)), *SMALL, "--out", str(out)]) == 0
    return out


def test_selection_parsed_with_default():
    assert Experiment().selection_fitness() == "rounded"
    assert from_dict({}).selection_fitness() == "rounded"
    for mode in ("rounded", "tiebreak", "unrounded"):
        assert from_dict({"selection": {"fitness": mode}}).selection_fitness() == mode
    assert from_dict({}).selection_fill() == "fronts"
    for fill in ("fronts", "objectives"):
        assert from_dict({"selection": {"fill": fill}}).selection_fill() == fill
    with pytest.raises(InputError, match="selection.fill: must be one of"):
        from_dict({"selection": {"fill": "best"}})
    with pytest.raises(InputError, match="selection.fitness: must be one of"):
        from_dict({"selection": {"fitness": "raw"}})
    with pytest.raises(InputError, match="selection.ties: unknown key"):
        from_dict({"selection": {"ties": "newer"}})
    with pytest.raises(InputError, match="selection: must be a table"):
        from_dict({"selection": "unrounded"})


def test_rounded_default_equals_explicit_rounded(tmp_path):
    a, b = _run(tmp_path, None, "default"), _run(tmp_path, "rounded", "explicit")
    with h5py.File(a / "run.h5") as fa, h5py.File(b / "run.h5") as fb:
        for key in fa["individuals"]:
            x, y = fa["individuals"][key][...], fb["individuals"][key][...]
            assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), key


@pytest.mark.parametrize("mode", ["tiebreak", "unrounded"])
def test_unrounded_selection_recorded_and_reports_rounded_f(tmp_path, mode):
    out = _run(tmp_path, mode, mode)
    run = Run(out)
    assert run.experiment["selection"] == {"fitness": mode}
    objs = run.ind["objectives"][:, 0]
    gains = run.ind["gains"][:, 0, :]
    # the recorded objective is still the published F on gains rounded to 2 decimals
    for f, g in zip(objs[:50], gains[:50]):
        assert f == gate_fitness(g, "nand", 2)
    # and the resumed checkpoint keeps the option
    st = json.loads((out / "checkpoint.json").read_text())
    assert st["experiment"]["selection"] == {"fitness": mode}


def test_unrounded_selection_differs_from_rounded(tmp_path):
    a, b = Run(_run(tmp_path, "rounded", "r")), Run(_run(tmp_path, "unrounded", "u"))
    # same seed, same draws until selection first decides differently: the runs part ways
    assert not np.array_equal(a.ind["stiffness"], b.ind["stiffness"])


def test_tiebreak_ranks_equal_age_and_f_by_the_unrounded_f(tmp_path):
    run = Run(_run(tmp_path, "tiebreak", "t"))
    pairs = 0
    for g in range(1, run.generations_done + 1):
        rows = run.rows(g, selected_only=False)
        age, f, rank = run.ind["age"][rows], run.ind["objectives"][rows][:, 0], run.ind["rank"][rows]
        raw = np.array([gate_fitness(x, "nand", None) for x in run.ind["gains"][rows][:, 0, :]])
        for i in range(len(rows)):
            for j in range(len(rows)):
                # of two candidates with the same age and rounded F, the one nearer the gate unrounded
                # dominates the other: it sits in a better front
                if age[i] == age[j] and f[i] == f[j] and raw[i] < raw[j]:
                    pairs += 1
                    assert rank[i] < rank[j]
    assert pairs > 0


def test_fill_objectives_gives_the_best_lineage_more_places(tmp_path):
    a = Run(_run(tmp_path, "unrounded", "fronts"))
    b = Run(_run(tmp_path, "unrounded", "objectives", fill="objectives"))
    assert b.experiment["selection"] == {"fitness": "unrounded", "fill": "objectives"}

    def best_clade_share(run):
        rows = run.rows(run.generations_done)
        best = rows[np.argmin(run.ind["objectives"][rows][:, 0])]
        return np.mean(run.ind["clade"][rows] == run.ind["clade"][best])

    assert best_clade_share(b) > best_clade_share(a)
    # AFPO's protection holds: every generation's newcomer (age 0) survives its first selection
    for g in range(1, b.generations_done + 1):
        rows = b.rows(g, selected_only=False)
        new = rows[(b.ind["parent"][rows] == -1) & (b.ind["age"][rows] == 0)]
        assert len(new) == 1 and b.ind["selected"][new[0]] == 1


def test_paper_experiment_files_keep_the_published_selection():
    from pathlib import Path
    from granwork.evolution.experiment import load
    root = Path(__file__).resolve().parent.parent / "experiments"
    for name in ("single_nand.toml", "polycomputation.toml"):
        e = load(root / name)
        assert (e.selection_fitness(), e.selection_fill()) == ("rounded", "fronts")


def test_unrounded_experiment_files():
    from pathlib import Path
    from granwork.evolution.experiment import load
    root = Path(__file__).resolve().parent.parent / "experiments"
    s, p = load(root / "single_nand_unrounded.toml"), load(root / "polycomputation_unrounded.toml")
    assert (s.population, s.generations, s.objectives) == (50, 500, ("nand@10",))
    assert (p.population, p.generations, p.objectives) == (100, 500, ("nand@10", "nand@20"))
    for e in (s, p):
        assert (e.selection_fitness(), e.selection_fill()) == ("unrounded", "objectives")


@pytest.mark.lammps
def test_auto_final_front_all_md_with_unrounded_selection(tmp_path):
    out = tmp_path / "auto"
    args = ["evolve", str(_toml(tmp_path, "unrounded", "objectives")), "--engine", "auto", "--population", "5",
            "--generations", "3", "--seed", "3", "--quiet", "--out", str(out)]
    assert cli.main(args) == 0
    run = Run(out)
    rows = run.rows(run.generations_done)
    front = rows[run.ind["pareto"][rows] == 1]
    assert len(front) and all(run.ind["engine"][r] == "lammps" for r in front)
    # the best of the final population (the material `granwork summary` reports) is MD-scored
    best = rows[np.lexsort((run.ind["id"][rows], run.ind["objectives"][rows][:, 0]))[0]]
    assert run.ind["engine"][best] == "lammps"


@pytest.mark.slow
def test_paper_size_unrounded_selection_beats_the_published_rule(tmp_path):
    """Seed 4, population 50, 500 generations, linear engine (about 2 minutes each): the
    published rule stops at F = 0.15, unrounded selection with the fittest-first fill reaches
    0.01 (measured; MD gives 0.01 accurate, 0.02 published for that material)."""
    from pathlib import Path
    root = Path(__file__).resolve().parent.parent / "experiments"
    best = {}
    for name in ("single_nand", "single_nand_unrounded"):
        out = tmp_path / name
        assert cli.main(["evolve", str(root / f"{name}.toml"), "--engine", "linear", "--seed", "4", "--quiet",
                         "--out", str(out)]) == 0
        run = Run(out)
        best[name] = float(run.best[-1, 0])
    assert best["single_nand"] >= 0.12
    assert best["single_nand_unrounded"] <= 0.05
