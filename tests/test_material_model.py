"""A material carries the model it was scored with: summary --best/--front, then evaluate, render
and the analyses, reproduce the run exactly (whatever fidelity, engine and overrides it used)."""
import json
import subprocess
import sys

import pytest

from granwork import cli
from granwork.errors import InputError
from granwork.system.material import from_dict, load_materials
from granwork.system.model import FIDELITIES, SPECS, model_for
from granwork.system.provenance import model_record

POLY = ["--objectives", "nand@10,nand@20", "--population", "3", "--generations", "1", "--quiet"]
# no fidelity key: the run takes the default preset (accurate)
DEFAULT_TOML = 'name = "plain"\nobjectives = ["nand@10", "nand@20"]\nengine = "lammps"\n'


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    (d / "plain.toml").write_text(DEFAULT_TOML)
    assert cli.main(["evolve", "--engine", "lammps", "--fidelity", "published", "--seed", "1", *POLY,
                     "--out", str(d / "published")]) == 0
    assert cli.main(["evolve", str(d / "plain.toml"), "--seed", "2", *POLY, "--out", str(d / "default")]) == 0
    # the linear engine with overrides that change the scores: every one must travel with the file
    assert cli.main(["evolve", "single_nand", "--engine", "linear", "--seed", "3", *POLY, "--amplitude", "0.0012",
                     "--mixing", "series", "--rounding", "none", "--out", str(d / "linear")]) == 0
    return d


def summary(folder, tmp_path, capsys):
    capsys.readouterr()
    best, front = tmp_path / f"{folder.name}-best.json", tmp_path / f"{folder.name}-front.json"
    assert cli.main(["summary", str(folder), "--json", "--best", str(best), "--front", str(front)]) == 0
    return json.loads(capsys.readouterr().out), best, front


def evaluate(path, *args):
    r = subprocess.run([sys.executable, "-m", "granwork.cli", "evaluate", str(path), "--json", *args],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return [json.loads(line) for line in r.stdout.splitlines()]


def by_objective(records):
    return {k: v for rec in records for k, v in rec["objectives"].items()}


@pytest.mark.parametrize("name", ["published", "default", "linear"])
def test_best_and_front_reevaluate_to_the_record_exactly(runs, tmp_path, capsys, name):
    s, best, front = summary(runs / name, tmp_path, capsys)
    d = json.loads(best.read_text())
    assert d["model"]["fidelity"] == {"published": "published", "default": "accurate", "linear": "published"}[name]
    assert set(d["model"]) == {"fidelity", "engine"} | set(SPECS)
    recs = evaluate(best)  # no option: the file says how
    assert [r["omega"] for r in recs] == [10.0, 20.0]
    assert by_objective(recs) == s["best"]["objectives"]
    for r in recs:  # bit for bit
        assert r["gains"] == s["best"]["gains"][f"nand@{r['omega']:g}"]
    members = load_materials(front)[0]
    assert len(members) == len(s["pareto_front"])
    recs = evaluate(front)
    for j, mem in enumerate(s["pareto_front"]):
        assert by_objective(recs[2 * j: 2 * j + 2]) == mem["objectives"]


def test_command_line_outranks_the_file_and_defaults_apply_without_one(runs, tmp_path, capsys):
    _, best, _ = summary(runs / "published", tmp_path, capsys)
    d = json.loads(best.read_text())
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps({k: v for k, v in d.items() if k not in ("model", "objectives")}))
    as_file = evaluate(best, "--omega", "10")[0]
    assert evaluate(bare, "--omega", "10", "--fidelity", "published")[0]["gains"] == as_file["gains"]
    # an explicit preset replaces the file's model; a field option changes only that field
    default = evaluate(bare, "--omega", "10")[0]
    assert evaluate(best, "--omega", "10", "--fidelity", "accurate")[0]["gains"] == default["gains"]
    assert default["gains"] != as_file["gains"]
    short = evaluate(bare, "--omega", "10", "--fidelity", "published", "--steps", "3000")[0]
    assert evaluate(best, "--omega", "10", "--steps", "3000")[0]["gains"] == short["gains"]
    linear = evaluate(bare, "--omega", "10", "--fidelity", "published", "--engine", "linear")[0]
    assert evaluate(best, "--omega", "10", "--engine", "linear")[0]["gains"] == linear["gains"]


def test_batch_of_materials_with_different_models(runs, tmp_path, capsys):
    files = [summary(runs / name, tmp_path, capsys)[1] for name in ("published", "default", "linear")]
    batch = tmp_path / "batch.json"
    batch.write_text(json.dumps({"materials": [json.loads(f.read_text()) for f in files]}))
    recs = evaluate(batch)
    assert len(recs) == 6
    for j, f in enumerate(files):
        assert by_objective(recs[2 * j: 2 * j + 2]) == json.loads(f.read_text())["objectives"]


def test_render_and_analyses_use_the_file_model(runs, tmp_path, capsys):
    _, best, _ = summary(runs / "published", tmp_path, capsys)
    assert cli.main(["render", str(best), "--out", str(tmp_path / "in")]) == 0
    meta = json.loads((tmp_path / "in" / "granwork.json").read_text())
    assert meta["omegas"] == [10.0, 20.0] and meta["model"] == model_for("published").to_dict()
    capsys.readouterr()
    assert cli.main(["response", str(best), "--out", str(tmp_path / "r"), "--no-figure", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    ev = evaluate(best, "--omega", "10")[0]
    assert res["steps"] == 10_000 and res["engine"] == "lammps"
    for c, g in ev["gains"].items():  # the published model has no correction: one gains path
        assert res["gains"][c] == pytest.approx(g, abs=1e-12)


GOOD = {"stiffness": [5.0] * 30, "input1": 0, "input2": 16}


@pytest.mark.parametrize("extra, field", [
    ({"model": {"stepz": 100}}, "model.stepz"),
    ({"model": {"steps": 99}}, "model.steps"),
    ({"model": {"steps": 2.5}}, "model.steps"),
    ({"model": {"amplitude": "1e-3"}}, "model.amplitude"),
    ({"model": {"warm_start": 1}}, "model.warm_start"),
    ({"model": {"contact": "hertz"}}, "model.contact"),
    ({"model": {"fidelity": "best"}}, "model.fidelity"),
    ({"model": {"engine": "gpu"}}, "model.engine"),
    ({"model": {"fidelity": "published", "settle": 3.0}}, "model.record"),  # published counts steps
    ({"model": {"steps": 3000, "settle": 3.0}}, "model.settle"),
    ({"model": {"fidelity": "published", "steps": None, "discard": None}}, "model.steps"),
    ({"model": []}, "model"),
    ({"objectives": "nand@10"}, "objectives"),
    ({"objectives": {"nand@ten": 0.1}}, "objectives"),
    ({"objectives": {"nand@10": "0.1"}}, "objectives.nand@10"),
    ({"objectives": {}}, "objectives"),
])
def test_bad_model_object_names_the_field(extra, field):
    with pytest.raises(InputError) as err:
        from_dict(GOOD | extra)
    assert err.value.field == field and "\n" not in str(err.value)
    with pytest.raises(InputError) as err:
        load_materials_from({"materials": [GOOD, GOOD | extra]})
    assert err.value.field == f"materials[1].{field}"


def load_materials_from(data):
    from granwork.system.material import materials_from_json
    return materials_from_json(data)


def test_model_object_round_trips_every_preset():
    for fidelity in FIDELITIES:
        model = model_for(fidelity, amplitude=1.5e-3, rounding=None)
        m = from_dict(GOOD | {"model": model_record(model, fidelity, "linear"), "objectives": ["nand@10"]})
        assert m.scoring.model == model and m.scoring.engine == "linear"
        assert from_dict(json.loads(json.dumps(m.to_dict()))).scoring == m.scoring
    partial = from_dict(GOOD | {"model": {"fidelity": "published", "amplitude": 2e-3}})
    assert partial.scoring.model == model_for("published", amplitude=2e-3)
