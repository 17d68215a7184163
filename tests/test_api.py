"""The Python interface: the README's example runs as written, and the exported names exist."""
from __future__ import annotations

import re
from pathlib import Path

import granwork

README = Path(__file__).resolve().parent.parent / "README.md"


def readme_example() -> str:
    text = README.read_text()
    section = text[text.index("## Python"):]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_readme_example_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    import matplotlib
    matplotlib.use("Agg")
    scope: dict = {}
    exec(compile(readme_example(), "README.md", "exec"), scope)
    ev, run = scope["ev"], scope["run"]
    assert ev.ok and set(ev.gains) == {10.0}
    assert (tmp_path / "runs" / "notebook" / "run.h5").exists()
    assert len(run.steps) == 3  # the random start and two generations


def test_exported_names_resolve():
    for name in granwork.__all__:
        assert getattr(granwork, name) is not None, name
    # the function, not the module of the same stage
    from granwork import evaluation
    assert granwork.evaluate is evaluation.evaluate and callable(granwork.evolve)


def test_api_evaluate_matches_the_cli_path():
    m = granwork.material(stiffness=[5.0] * 15 + [7.0] * 15, input1=4, input2=11)
    model = granwork.model_for("published")
    eng = granwork.make_engine("linear")
    a = granwork.evaluate(m, model, [10.0], engine=eng)
    from granwork.evaluation import engine_gains
    g, _ = engine_gains(eng, m, model, [10.0])
    assert a.gains[10.0].tolist() == g[10.0][:, 0].tolist()


def test_bad_input_raises_input_error(tmp_path):
    import pytest
    with pytest.raises(granwork.InputError, match="stiffness"):
        granwork.material(stiffness=[50.0] * 30, input1=4, input2=11)
    with pytest.raises(granwork.InputError):
        granwork.evolve(tmp_path / "r", population=-3, engine="linear")
    assert not (tmp_path / "r").exists()
