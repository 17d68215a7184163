"""granwork evolve end to end: reproducible serially, with --workers and under mpiexec; kills at any
moment and Ctrl-C resume to the same run; bad experiments are refused before anything is made."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from granwork import cli
from granwork.evolution.afpo import genome_key
from granwork.system.material import from_dict

VENV_BIN = Path(sys.executable).parent
# the paper's AFPO (no memetic polish), named: the default experiment is the memetic one
SMALL = ["single_nand", "--engine", "linear", "--population", "8", "--generations", "6", "--seed", "4", "--quiet"]


def content(path):
    """Every dataset and attribute of run.h5 except wall-clock timing and where the run ran."""
    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if name.startswith("timing"):
                return
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[...]
            for key, value in obj.attrs.items():
                if key != "execution":
                    out[f"{name}@{key}"] = value
        f.visititems(visit)
    return out


def same(a, b):
    assert a.keys() == b.keys()
    for key in a:
        x, y = np.asarray(a[key]), np.asarray(b[key])
        if x.dtype.kind == "f":
            assert np.array_equal(x, y, equal_nan=True), key
        else:
            assert np.array_equal(x, y), key


FAULTS = Path(__file__).resolve().with_name("faults.py")  # granwork with faults injected (tests only)


def granwork_cmd(faults=False):
    return [sys.executable, str(FAULTS)] if faults else [sys.executable, "-m", "granwork.cli"]


def evolve(args, cwd, env_extra=None, mpi=0, check=True, timeout=120):
    """``granwork evolve ARGS`` in a subprocess; through tests/faults.py if ``env_extra`` asks for faults."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRANWORK_FAULT_")}
    env.update(env_extra or {})
    cmd = [*granwork_cmd(any(k.startswith("GRANWORK_FAULT_") for k in env_extra or {})), "evolve", *args]
    if mpi:
        cmd = [str(VENV_BIN / "mpiexec"), "-n", str(mpi), *cmd]
    p = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    if check:
        assert p.returncode == 0, p.stderr
    return p


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("ref")
    evolve(SMALL + ["--out", "run"], d)
    return d / "run"


def test_serial_workers_and_mpi_identical(reference, tmp_path):
    ref = content(reference / "run.h5")
    evolve(SMALL + ["--out", "w2", "--workers", "2"], tmp_path)
    same(ref, content(tmp_path / "w2" / "run.h5"))
    evolve(SMALL + ["--out", "mpi"], tmp_path, mpi=3)
    same(ref, content(tmp_path / "mpi" / "run.h5"))
    with h5py.File(tmp_path / "mpi" / "run.h5") as f:
        execution = json.loads(f["parameters"].attrs["execution"])
    assert execution["runner"] == "mpi" and execution["workers"] == 2


def test_other_seed_differs(reference, tmp_path):
    evolve([a if a != "4" else "5" for a in SMALL] + ["--out", "s5"], tmp_path)
    with h5py.File(tmp_path / "s5" / "run.h5") as f, h5py.File(reference / "run.h5") as g:
        assert not np.array_equal(f["individuals/stiffness"][:8], g["individuals/stiffness"][:8])


@pytest.mark.parametrize("kills", [
    ["evaluating@0"],                   # before the first checkpoint: start again from nothing
    ["evaluating@3"],                   # during an evaluation batch
    ["journal@2"],                      # half a journal line on disk
    ["h5@4"],                           # inside the run.h5 append
    ["checkpoint@3"],                   # temporary checkpoint written, not yet renamed
    ["checkpoint@1", "journal@3", "h5@5", "evaluating@6"],  # four kills in one run
])
def test_sigkill_anywhere_then_resume_is_identical(reference, tmp_path, kills):
    started = False
    for hook in kills:
        args = ["--resume", "run"] if started else SMALL + ["--out", "run"]
        p = evolve(args, tmp_path, {"GRANWORK_FAULT_EVOLVE": hook}, check=False)
        assert p.returncode == -signal.SIGKILL, p.stderr
        started = (tmp_path / "run" / "checkpoint.json").exists()
        if started:  # the checkpoint is always whole (run.h5 may be torn: resume rebuilds it)
            assert json.loads((tmp_path / "run" / "checkpoint.json").read_text())["generation"] >= 0
    evolve(["--resume", "run"] if started else SMALL + ["--out", "run"], tmp_path)
    same(content(reference / "run.h5"), content(tmp_path / "run" / "run.h5"))
    ref_j = (reference / "journal.jsonl").read_text().splitlines()
    got_j = (tmp_path / "run" / "journal.jsonl").read_text().splitlines()
    def pool(line):
        return [{k: v for k, v in r.items() if k != "seconds"} for r in json.loads(line)["pool"]]
    assert len(got_j) == len(ref_j)
    assert all(pool(x) == pool(y) for x, y in zip(ref_j, got_j))


def test_sigint_checkpoints_exits_130_and_resumes(reference, tmp_path):
    env = dict(os.environ, GRANWORK_FAULT_EVOLVE="evaluating@3:sleep=60")
    p = subprocess.Popen([*granwork_cmd(True), "evolve", *SMALL, "--out", "run"], cwd=tmp_path,
                         env=env, stderr=subprocess.PIPE, text=True)
    ck = tmp_path / "run" / "checkpoint.json"
    deadline = time.time() + 60
    while time.time() < deadline:
        if ck.exists() and json.loads(ck.read_text())["generation"] == 2:
            break
        time.sleep(0.05)
    time.sleep(0.3)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 130, err
    assert "--resume" in err and "Traceback" not in err
    assert json.loads(ck.read_text())["generation"] == 2
    evolve(["--resume", "run"], tmp_path)
    same(content(reference / "run.h5"), content(tmp_path / "run" / "run.h5"))


def test_resume_extends_a_finished_run(tmp_path):
    base = [a for a in SMALL]
    evolve(base + ["--out", "short", "--generations", "3"], tmp_path)
    p = evolve(["--resume", "short"], tmp_path)
    assert "already complete" in p.stderr
    evolve(["--resume", "short", "--generations", "6", "--workers", "2"], tmp_path)
    evolve(base + ["--out", "long"], tmp_path)
    same(content(tmp_path / "long" / "run.h5"), content(tmp_path / "short" / "run.h5"))


def test_resume_refuses_changed_settings(reference, tmp_path, capsys):
    assert cli.main(["evolve", "--resume", str(reference), "--seed", "9"]) == 2
    assert "--seed: cannot change when resuming" in capsys.readouterr().err
    assert cli.main(["evolve", "--resume", str(tmp_path)]) == 2
    assert "no checkpoint.json" in capsys.readouterr().err


def test_lineage_ages_and_cache(reference):
    with h5py.File(reference / "run.h5") as f:
        ind = {k: f["individuals"][k][...] for k in f["individuals"]}
        evaluations = f["observables/evaluations/value"][-1]
    gens = ind["generation"]
    by_gen = {}
    for r in range(len(gens)):
        by_gen.setdefault(int(gens[r]), {})[int(ind["id"][r])] = r
    for g in range(1, int(gens.max()) + 1):
        prev = {i: r for i, r in by_gen[g - 1].items() if ind["selected"][r]}
        assert len(prev) == 8
        newcomers = 0
        for i, r in by_gen[g].items():
            if i in prev:  # a survivor: one generation older, not simulated again
                assert ind["age"][r] == ind["age"][prev[i]] + 1 and not ind["evaluated"][r]
            elif ind["parent"][r] == -1:
                newcomers += 1
                assert ind["age"][r] == 0 and ind["clade"][r] == i
            else:
                pr = prev[int(ind["parent"][r])]
                assert ind["clade"][r] == ind["clade"][pr]
                assert ind["age"][r] == ind["age"][pr] + 1  # inherits the parent's (advanced) age
                assert not np.array_equal(ind["stiffness"][r], ind["stiffness"][pr]) or \
                    (ind["input1"][r], ind["input2"][r]) != (ind["input1"][pr], ind["input2"][pr])
        assert newcomers == 1 and len(by_gen[g]) == 16
    # an unchanged genome is never simulated twice
    keys = [genome_key(from_dict({"stiffness": list(ind["stiffness"][r]), "input1": int(ind["input1"][r]),
                                  "input2": int(ind["input2"][r])})) for r in np.flatnonzero(ind["evaluated"])]
    assert len(keys) == len(set(keys)) == evaluations


# --- bad input ------------------------------------------------------------------------------

BAD_TOML = [
    ("population = 50\ncolour = 3\n", "colour: unknown key"),
    ("population = \"50\"\n", "population: must be an integer >= 2"),
    ("population = 0\n", "population: must be an integer >= 2"),
    ("generations = -1\n", "generations: must be an integer >= 1"),
    ("generations = 0\n", "generations: must be an integer >= 1"),
    ("workers = 0\n", "workers: must be an integer >= 1"),
    ("seed = 1.5\n", "seed: must be an integer"),
    ("objectives = [\"nand@x\"]\n", "objectives:"),
    ("engine = \"gpu\"\n", "engine: must be one of"),
    ("[model]\nsteps = 10\n", "model.steps: must be an integer >= 100"),
    ("[model]\ntemperature = 1\n", "model.temperature: unknown key"),
    ("[lattice]\nrows = true\n", "lattice.rows: must be an integer"),
    ("[evolve]\nomega = 1\n", "evolve.omega: must be true or false"),
    ("[evolve]\nomega_range = [5, 2]\n", "evolve.omega_range"),
    ("objectives = [\"nand@10\", \"nand@10.0\"]\n", "nand@10 is listed twice"),
    ("population = 50\npopulation = 60\n", "is not valid TOML"),
    ("population = [\n", "is not valid TOML"),
]


@pytest.mark.parametrize("text, message", BAD_TOML)
def test_bad_experiment_file(tmp_path, capsys, text, message):
    f = tmp_path / "exp.toml"
    f.write_text(text)
    assert cli.main(["evolve", str(f), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("args, message", [
    (["--population", "0"], "--population must be an integer >= 2"),
    (["--generations", "-3"], "--generations must be an integer >= 1"),
    (["--workers", "0"], "--workers must be an integer >= 1"),
    (["--objectives", "nand@10,nope@20"], "the gate must be one of"),
    (["--evolve", "mass"], "--evolve: 'mass'"),
    (["--rows", "3", "--cols", "3", "--output", "40"], "--output: must be an integer in [0, 8]"),
    (["--omega", "5000", "--objectives", "nand"], "--omega"),
])
def test_bad_options(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) if "must be an integer >=" in message else _nothing():
        code = cli.main(["evolve", *args, "--engine", "linear", "--out", str(tmp_path / "run")])
        assert code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_unwritable_output_found_before_computing(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert cli.main(["evolve", *SMALL, "--out", str(blocker / "run")]) == 2
    assert "--out:" in capsys.readouterr().err
    assert cli.main(["evolve", *SMALL, "--out", "/proc/granwork-run"]) == 2
    assert "not writable" in capsys.readouterr().err
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "data.txt").write_text("keep me")
    assert cli.main(["evolve", *SMALL, "--out", str(tmp_path / "full")]) == 2
    assert "not empty" in capsys.readouterr().err
    assert (tmp_path / "full" / "data.txt").read_text() == "keep me"


def test_default_run_folder_and_experiment(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["evolve", "--engine", "linear", "--population", "4", "--generations", "1", "--quiet"]) == 0
    run = tmp_path / "runs" / "single_nand_gradient-seed1"  # the default: the best configuration measured
    with h5py.File(run / "run.h5") as f:
        exp = json.loads(f["parameters"].attrs["experiment"])
        assert list(f["parameters"].attrs["objectives"]) == ["nand@10"]
        assert f["parameters"].attrs["lammps_version"] and f["h5md/creator"].attrs["name"] == "granwork"
    assert exp["name"] == "single_nand_gradient" and exp["objectives"] == ["nand@10"] and exp["polish"]
    assert "gen 1/1" in (run / "evolve.log").read_text()


def test_paper_experiment_files():
    from granwork.evolution.experiment import load
    root = Path(__file__).resolve().parent.parent / "experiments"
    s, p = load(root / "single_nand.toml"), load(root / "polycomputation.toml")
    assert (s.population, s.generations, s.objectives) == (50, 500, ("nand@10",))
    assert (p.population, p.generations, p.objectives) == (100, 500, ("nand@10", "nand@20"))


def test_lammps_engine_serial_equals_workers(tmp_path):
    args = ["--engine", "lammps", "--population", "3", "--generations", "2", "--seed", "2", "--quiet"]
    evolve(args + ["--out", "a"], tmp_path, timeout=300)
    evolve(args + ["--out", "b", "--workers", "2"], tmp_path, timeout=300)
    same(content(tmp_path / "a" / "run.h5"), content(tmp_path / "b" / "run.h5"))
    with h5py.File(tmp_path / "a" / "run.h5") as f:
        assert set(f["individuals/engine"].asstr()[...]) == {"lammps"}
        assert f["individuals/failed"][...].sum() == 0


def test_auto_engine_confirms_with_md(tmp_path):
    args = ["--engine", "auto", "--population", "4", "--generations", "2", "--seed", "3", "--quiet", "--out", "a"]
    evolve(args, tmp_path, timeout=300)
    with h5py.File(tmp_path / "a" / "run.h5") as f:
        ind = {k: f["individuals"][k][...] for k in ("generation", "selected", "objectives", "pareto", "id")}
        engine = f["individuals/engine"].asstr()[...]
    assert set(engine) == {"linear", "lammps"}
    for g in range(3):
        rows = np.flatnonzero((ind["generation"] == g) & (ind["selected"] == 1))
        best = rows[np.lexsort((ind["id"][rows], ind["objectives"][rows, 0]))[0]]
        assert engine[best] == "lammps"
    last = np.flatnonzero((ind["generation"] == 2) & (ind["pareto"] == 1))
    assert all(engine[r] == "lammps" for r in last)
