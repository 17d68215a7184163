"""granwork plot: the three evolution figures are written, readable, for one and several runs."""
import pytest

from granwork import cli


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    for seed in (1, 2):
        assert cli.main(["evolve", "--engine", "linear", "--population", "8", "--generations", "6", "--seed",
                         str(seed), "--objectives", "nand@10,nand@20", "--quiet", "--out", str(d / f"s{seed}")]) == 0
    assert cli.main(["evolve", "--engine", "linear", "--population", "8", "--generations", "6", "--quiet",
                     "--out", str(d / "one")]) == 0
    return d


def _png(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    return data


def test_several_runs(runs, tmp_path, capsys):
    assert cli.main(["plot", str(runs / "s1"), str(runs / "s2"), "--out", str(tmp_path / "f"), "--pdf"]) == 0
    for name in ("fitness", "s1-clades", "s1-pareto", "s2-clades", "s2-pareto"):
        _png(tmp_path / "f" / f"{name}.png")
        assert (tmp_path / "f" / f"{name}.pdf").read_bytes()[:4] == b"%PDF"


def test_single_objective_run(runs, tmp_path):
    assert cli.main(["plot", str(runs / "one"), "--out", str(tmp_path / "g")]) == 0
    assert {p.name for p in (tmp_path / "g").iterdir()} == {"fitness.png", "one-clades.png", "one-pareto.png"}


def test_refuses_mixed_objectives_and_missing_runs(runs, tmp_path, capsys):
    assert cli.main(["plot", str(runs / "s1"), str(runs / "one"), "--out", str(tmp_path / "h")]) == 2
    assert "differ" in capsys.readouterr().err
    assert cli.main(["plot", str(tmp_path / "nothing"), "--out", str(tmp_path / "h")]) == 2
    assert "no run.h5" in capsys.readouterr().err


def test_compare_draws_each_run(runs, tmp_path):
    """--compare: one best and one mean curve per run and objective, labelled with the run."""
    from granwork.commands.common import open_run
    from granwork.figures import evolution as fe
    fig = fe.compare([open_run(str(runs / "s1")), open_run(str(runs / "s2"))])
    for ax in fig.axes:
        labels = [line.get_label() for line in ax.get_lines()]
        assert labels == ["s1: best", "s1: mean", "s2: best", "s2: mean"]
    assert cli.main(["plot", str(runs / "s1"), str(runs / "s2"), "--compare", "--out", str(tmp_path / "c")]) == 0
    _png(tmp_path / "c" / "fitness.png")
