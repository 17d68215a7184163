"""An overnight run on a shared machine: failing candidates are recorded and the run goes on;
SIGKILL anywhere (and during --resume), SIGINT/SIGTERM, dead workers (pool and MPI) and a full
disk never cost a generation or leave a run that differs from the uninterrupted one."""
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from granwork.evolution.parallel import Task, evaluate_task
from granwork.evolution.runstore import RunFolder
from test_evolve import SMALL, content, evolve, granwork_cmd, same

SOFT = {"stiffness": [1.0] * 30, "input1": 7, "input2": 20}
STIFF = {"stiffness": [10.0] * 30, "input1": 7, "input2": 20}
# amplitude 0.02 (a fifth of the diameter): the soft packing responds, the stiff one runs away
FAILING_MODEL = ["--engine", "lammps", "--fidelity", "published", "--steps", "2000", "--amplitude", "0.02"]


def granwork(*args, cwd=None, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "granwork.cli", *args], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=timeout)


# --- failing candidates -----------------------------------------------------------------------

def test_batch_goes_on_past_failing_materials(tmp_path):
    f = tmp_path / "batch.json"
    f.write_text(json.dumps({"materials": [STIFF, SOFT, STIFF, SOFT]}))
    r = granwork("evaluate", "--batch", str(f), "--json", *FAILING_MODEL[2:])
    assert r.returncode == 1, r.stderr  # some failed
    lines = [json.loads(x) for x in r.stdout.splitlines()]
    assert [x["status"] for x in lines] == ["failed", "ok", "failed", "ok"]
    assert all(x["reason"] and x["fitness"] is None for x in lines[::2])
    assert lines[1]["gains"] == lines[3]["gains"]  # the failure left the engine sound
    r = granwork("evaluate", "--batch", str(f), *FAILING_MODEL[2:])  # human form: FAILED with the reason
    assert r.stdout.count("FAILED (") == 2 and "Traceback" not in r.stderr


def test_engine_is_sound_after_lost_atoms():
    from granwork.evaluation import evaluate, make_engine
    from granwork.system.material import from_dict
    from granwork.system.model import model_for
    eng = make_engine("lammps")
    model = model_for("published", steps=2000)
    good = evaluate(from_dict(SOFT), model, [10.0], engine=eng)
    lost = evaluate(from_dict(STIFF), model_for("published", steps=2000, amplitude=0.1), [10.0], engine=eng)
    assert not lost.ok and "Lost atoms" in lost.reason and "lower --amplitude" in lost.reason
    again = evaluate(from_dict(SOFT), model, [10.0], engine=eng)
    assert again.ok and np.array_equal(again.gains[10.0], good.gains[10.0])


class _Broken:
    name = "stub"

    def __init__(self, mode):
        self.mode = mode

    def relax(self, m, model):
        from granwork.system.state import Packing
        if self.mode == "raise":
            raise ZeroDivisionError("a bug a material provokes")
        return Packing(relaxed=m.lattice.positions())

    def drive(self, m, model, packing, scene, tracked):
        from granwork.system.state import Run, Trace
        nan = [Trace(phasors={w: np.full(len(tracked), np.nan + 0j)}) for _, w in scene]
        return Run(packing, tuple(scene), list(tracked), nan, model)


@pytest.mark.parametrize("mode, reason", [("raise", "a bug a material provokes"), ("nan", "non-finite")])
def test_engine_errors_and_nan_are_failed_results(mode, reason):
    from granwork.system.model import model_for
    task = Task(SOFT | {"rows": 5, "cols": 6}, model_for("published").to_dict(), (10.0,), "lammps")
    r = evaluate_task(task, _Broken(mode))
    assert r["status"] == "failed" and reason in r["reason"] and r["gains"] is None
    json.dumps(r)  # JSON-able, as the journal needs


def test_failing_candidates_inside_an_evolve_run(tmp_path):
    args = FAILING_MODEL + ["--population", "6", "--generations", "2", "--seed", "1", "--quiet", "--out", "run"]
    evolve(args, tmp_path, timeout=300)
    with h5py.File(tmp_path / "run" / "run.h5") as f:
        failed = f["individuals/failed"][...].astype(bool)
        evaluated = f["individuals/evaluated"][...].astype(bool)
        objectives = f["individuals/objectives"][...]
        failures = int(f["observables/failures/value"][-1])
    assert failed.any() and (~failed).any(), "the amplitude should make some, not all, candidates fail"
    assert np.all(objectives[failed] == 1e9) and np.all(objectives[~failed] < 1e9)  # the worst fitness
    assert failures == int((failed & evaluated).sum())
    journal = [json.loads(x) for x in (tmp_path / "run" / "journal.jsonl").read_text().splitlines()]
    reasons = [r["reason"] for g in journal for r in g["pool"] if r["status"] != "ok"]
    assert reasons and all(reasons)
    s = json.loads(granwork("summary", str(tmp_path / "run"), "--json").stdout)
    assert s["failures"] == failures and s["generations_done"] == 2
    assert "failed %d" % failures in granwork("summary", str(tmp_path / "run")).stdout


# --- SIGKILL at many places -------------------------------------------------------------------

@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("ref")
    evolve(SMALL + ["--out", "run"], d)
    return d / "run"


def _journal_pools(run):
    return [[{k: v for k, v in r.items() if k != "seconds"} for r in json.loads(x)["pool"]]
            for x in (run / "journal.jsonl").read_text().splitlines()]


def _consistent(run: Path, last_gen: int) -> int:
    """After a kill: no checkpoint (nothing resumable yet) or a whole one whose journal prefix holds
    generations 0..g in order; g never goes back. Returns g (-1: none)."""
    if not (run / "checkpoint.json").exists():
        assert last_gen == -1, "a checkpoint disappeared"
        return -1
    st = RunFolder(run).check_resumable()
    assert st["generation"] >= last_gen
    return st["generation"]


# Ten places not covered by tests/test_evolve.py (which has evaluating@0, @3, @6, journal@2, @3,
# h5@4, @5, checkpoint@1, @3): in generation 0 before any checkpoint, in the middle, in the last
# generation, and while --resume rebuilds run.h5. run.h5 is appended every generation here (the
# places are in the order of one generation's writes); test_sigkill_inside_a_many_generation_append
# kills inside the appends of several generations that small quick generations get.
KILL_SEQUENCE = ["journal@0", "checkpoint@0", "h5@0", "evaluating@1", "h5@2", "rebuild@1", "evaluating@5",
                 "journal@6", "h5@6", "checkpoint@6"]


def test_sigkill_at_ten_more_places_then_resume_is_identical(reference, tmp_path):
    run = tmp_path / "run"
    gen = -1
    for hook in KILL_SEQUENCE:
        args = ["--resume", "run"] if gen >= 0 else SMALL + ["--out", "run"]
        p = evolve(args, tmp_path, {"GRANWORK_FAULT_EVOLVE": hook, "GRANWORK_FAULT_H5_BATCH": "1"}, check=False)
        assert p.returncode == -signal.SIGKILL, (hook, p.stderr)
        gen = _consistent(run, gen)
    assert gen == 5  # the last kills were all in generation 6, after 5 was checkpointed
    evolve(["--resume", "run"], tmp_path)
    same(content(reference / "run.h5"), content(run / "run.h5"))
    assert _journal_pools(run) == _journal_pools(reference)
    assert not list(run.glob("*.tmp"))


def test_sigkill_inside_a_many_generation_append(reference, tmp_path):
    """Generations appended to run.h5 three at a time (48 rows: 16 a generation): a kill inside the
    append of generations 1-3 leaves run.h5 without them and the checkpoint of 3 unwritten (that
    of 2 may still have been in flight: 1 or 2); one inside the append of 4-6 (at the end) the
    checkpoint of 4 or 5. Each resume gives the uninterrupted run's files."""
    run = tmp_path / "run"
    batch = {"GRANWORK_FAULT_H5_BATCH": "48"}
    p = evolve(SMALL + ["--out", "run"], tmp_path, {"GRANWORK_FAULT_EVOLVE": "h5@2"} | batch, check=False)
    assert p.returncode == -signal.SIGKILL, p.stderr
    gen = _consistent(run, -1)
    assert gen in (1, 2)
    with h5py.File(run / "run.h5") as f:
        assert list(f["generations/step"][:]) == [0]
    p = evolve(["--resume", "run"], tmp_path, {"GRANWORK_FAULT_EVOLVE": "h5@6"} | batch, check=False)
    assert p.returncode == -signal.SIGKILL, p.stderr
    assert _consistent(run, gen) in (4, 5)
    evolve(["--resume", "run"], tmp_path)
    same(content(reference / "run.h5"), content(run / "run.h5"))
    assert _journal_pools(run) == _journal_pools(reference)


def test_sigkill_at_random_moments_then_resume_is_identical(reference, tmp_path):
    """Kills at random times (fixed seed) until the run completes: each resume continues from
    the last checkpoint, and the end result is the uninterrupted run."""
    rng = random.Random(2024)
    run = tmp_path / "run"
    gen, kills, places = -1, 0, set()
    env = dict(os.environ)
    final = (reference / "journal.jsonl").stat().st_size
    for _ in range(40):
        args = ["--resume", "run"] if gen >= 0 else SMALL + ["--out", "run"]
        started = time.time_ns()
        p = subprocess.Popen([sys.executable, "-m", "granwork.cli", "evolve", *args], cwd=tmp_path, env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        # kill when the journal has grown past a random fraction of its final size, a random few
        # milliseconds later: anywhere in evaluation, journal, run.h5 append or checkpoint
        journal = run / "journal.jsonl"
        # what the resume keeps of the journal (its checkpoint's prefix): a line written after the
        # last checkpoint is truncated, so measuring from the file's end could aim every later kill
        # at the moment the process starts, before it has done anything
        now = json.loads((run / "checkpoint.json").read_text())["journal_bytes"] if gen >= 0 else 0
        # at most 40% of what is left, so that several kills land before the run can finish
        target = now + rng.uniform(0.0, 0.4) * (final - now)
        while p.poll() is None:
            # this process's own journal (a resume first truncates what the last one left)
            if journal.exists() and (st := journal.stat()).st_mtime_ns > started and st.st_size >= target:
                break
            time.sleep(0.002)
        time.sleep(rng.uniform(0.0, 0.08))
        if p.poll() is None:
            p.kill()
            kills += 1
        p.wait()
        p.stderr.close()
        if p.returncode == 0:
            if kills >= 3 and len(places) >= 2:
                break
            # the run outran the kills (a busy machine): start again; the rng keeps its sequence
            shutil.rmtree(run)
            gen = -1
            continue
        assert p.returncode == -signal.SIGKILL
        gen = _consistent(run, gen)
        if json.loads((run / "checkpoint.json").read_text())["complete"]:
            # killed after its last checkpoint (a quick run can finish inside the kill's delay): every
            # later resume would only be killed while it rebuilds run.h5, the one place left (40
            # kills at generation 6 on a busy machine); as when the run outran the kill, start again
            if kills >= 3 and len(places) >= 2:
                evolve(["--resume", "run"], tmp_path)
                break
            shutil.rmtree(run)
            gen = -1
            continue
        places.add(gen)
    else:
        evolve(["--resume", "run"], tmp_path)
    print(f"random kills: {kills}, checkpointed generation at each kill: {sorted(places)}")
    assert kills >= 3 and len(places) >= 2
    same(content(reference / "run.h5"), content(run / "run.h5"))
    assert _journal_pools(run) == _journal_pools(reference)


# --- signals ----------------------------------------------------------------------------------

def _start_and_signal(tmp_path, hook, sig, wait_gen):
    env = dict(os.environ, GRANWORK_FAULT_EVOLVE=hook)
    p = subprocess.Popen([*granwork_cmd(True), "evolve", *SMALL, "--out", "run"], cwd=tmp_path,
                         env=env, stderr=subprocess.PIPE, text=True)
    marker = tmp_path / "run" / ("checkpoint.json.tmp" if hook.startswith("checkpoint") else "checkpoint.json")
    deadline = time.time() + 60
    while time.time() < deadline:
        if marker.exists() and (marker.name.endswith(".tmp") or json.loads(marker.read_text())["generation"] >= wait_gen):
            break
        time.sleep(0.02)
    time.sleep(0.3)
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    return p.returncode, err


def test_sigint_while_checkpointing_waits_for_the_checkpoint(reference, tmp_path):
    # the signal arrives with the temporary checkpoint of generation 3 written, not yet renamed
    code, err = _start_and_signal(tmp_path, "checkpoint@3:sleep=3", signal.SIGINT, 3)
    assert code == 130 and "Traceback" not in err, err
    # 3, or 4: the checkpoint is written in a thread (runstore.Durability) while the master goes
    # on, and a master that had finished generation 4 (its journal line and run.h5 rows, waiting
    # to hand over its checkpoint) checkpoints it too before it stops
    st = RunFolder(tmp_path / "run").check_resumable()
    assert st["generation"] in (3, 4)
    assert not (tmp_path / "run" / "checkpoint.json.tmp").exists()
    evolve(["--resume", "run"], tmp_path)
    same(content(reference / "run.h5"), content(tmp_path / "run" / "run.h5"))


def test_sigterm_checkpoints_exits_143(reference, tmp_path):
    code, err = _start_and_signal(tmp_path, "evaluating@4:sleep=60", signal.SIGTERM, 3)
    assert code == 143 and "--resume" in err and "Traceback" not in err, err
    # stopped while evaluating generation 4: the message names the checkpoint's generation
    assert "generation 3 is checkpointed" in err and RunFolder(tmp_path / "run").check_resumable()["generation"] == 3
    # the rows of the quick generations 1-3 (waiting for one append) were written before it stopped
    with h5py.File(tmp_path / "run" / "run.h5") as f:
        assert list(f["generations/step"][:]) == [0, 1, 2, 3]
    evolve(["--resume", "run"], tmp_path)
    same(content(reference / "run.h5"), content(tmp_path / "run" / "run.h5"))


# --- dead workers -----------------------------------------------------------------------------

def test_dead_pool_worker_is_replaced_and_the_run_is_identical(reference, tmp_path):
    hook = f"exit@3:once={tmp_path / 'died'}"  # one worker dies once, in its third evaluation
    p = evolve(SMALL + ["--out", "run", "--workers", "2"], tmp_path, {"GRANWORK_FAULT_WORKER": hook}, timeout=180)
    assert (tmp_path / "died").exists()
    assert "Traceback" not in p.stderr
    same(content(reference / "run.h5"), content(tmp_path / "run" / "run.h5"))


def test_pool_that_keeps_dying_stops_with_the_checkpoint_intact(reference, tmp_path):
    # every worker dies in its first task, in generation 0: nothing to keep, and it says so
    p = evolve(SMALL + ["--out", "run", "--workers", "2"], tmp_path, {"GRANWORK_FAULT_WORKER": "exit@1"},
               check=False, timeout=180)
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "worker processes died" in p.stderr
    assert "nothing was checkpointed" in p.stderr and not (tmp_path / "run" / "checkpoint.json").exists()
    # extending a finished run: the workers die in the first new generation; the checkpoint,
    # journal and run.h5 stay those of the finished run, which resumes normally afterwards
    run = tmp_path / "extended"
    shutil.copytree(reference, run)
    p = evolve(["--resume", str(run), "--generations", "8", "--workers", "2"], tmp_path,
               {"GRANWORK_FAULT_WORKER": "exit@1"}, check=False, timeout=180)
    assert p.returncode == 1 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "worker processes died" in p.stderr and "generation 6 is checkpointed" in p.stderr
    for name in ("checkpoint.json", "journal.jsonl"):
        assert (run / name).read_bytes() == (reference / name).read_bytes(), name
    # every record the same; only the experiment attribute already carries the new length
    ref_h5, run_h5 = content(reference / "run.h5"), content(run / "run.h5")
    ref_exp, run_exp = (json.loads(str(d.pop("parameters@experiment"))) for d in (ref_h5, run_h5))
    same(ref_h5, run_h5)
    assert run_exp == ref_exp | {"generations": 8}
    assert RunFolder(run).check_resumable()["generation"] == RunFolder(reference).check_resumable()["generation"]
    evolve(["--resume", str(run), "--generations", "8"], tmp_path)
    with h5py.File(run / "run.h5") as f:
        assert set(f["individuals/generation"][...].tolist()) == set(range(9))  # 0 and 8 more


def test_mpi_worker_rank_dies_then_resume_is_identical(reference, tmp_path):
    """A worker rank os._exit()s during generation 3's evaluations: mpiexec ends the job (the
    subprocess timeout guarantees the test never hangs); the checkpoint is whole and --resume
    (here serially) gives the uninterrupted run."""
    p = evolve(SMALL + ["--out", "run"], tmp_path, {"GRANWORK_FAULT_WORKER": "exit@13:rank=1"}, mpi=3,
               check=False, timeout=120)
    assert p.returncode != 0
    st = RunFolder(tmp_path / "run").check_resumable()
    assert 0 <= st["generation"] < 6
    evolve(["--resume", "run"], tmp_path, timeout=120)
    same(content(reference / "run.h5"), content(tmp_path / "run" / "run.h5"))


def test_mpi_master_does_not_wait_forever(monkeypatch):
    """Results that never come back (a dead rank that mpiexec did not reap) end the wait with
    WorkerLost after the per-evaluation timeout, which the command turns into one line, exit 1."""
    from concurrent.futures import ThreadPoolExecutor
    from granwork.evolution.parallel import ExecutorRunner, WorkerLost

    class Stuck(ThreadPoolExecutor):
        def map(self, fn, tasks, timeout=None):
            return super().map(lambda t: time.sleep(0.5), tasks, timeout=timeout)
    monkeypatch.setenv("GRANWORK_TASK_TIMEOUT", "0.01")
    with Stuck(2) as ex:
        t0 = time.time()
        with pytest.raises(WorkerLost, match="no results"):
            ExecutorRunner(ex, 2).map([1, 2, 3])
        assert time.time() - t0 < 0.4


# --- the disk ---------------------------------------------------------------------------------

def test_full_disk_found_before_computing(tmp_path):
    p = evolve(SMALL + ["--out", "run"], tmp_path, {"GRANWORK_FAULT_EVOLVE": "probe=enospc"}, check=False)
    assert p.returncode == 2 and "full (No space left on device" in p.stderr and "--out" in p.stderr
    assert not (tmp_path / "run").exists()


def test_full_tmpfs_found_before_computing(tmp_path):
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)],
                                           capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        p = evolve(SMALL + ["--out", str(mnt / "run")], tmp_path, check=False)
        assert p.returncode == 2 and "No space left" in p.stderr, p.stderr
        assert list(mnt.iterdir()) == []
    finally:
        subprocess.run(["umount", str(mnt)], check=True)


def test_resume_on_a_full_disk_is_refused_untouched(reference, tmp_path):
    import shutil
    shutil.copytree(reference, tmp_path / "run")
    before = {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir()}
    p = evolve(["--resume", "run", "--generations", "8"], tmp_path, {"GRANWORK_FAULT_EVOLVE": "probe=enospc"},
               check=False)
    assert p.returncode == 2 and "--resume" in p.stderr and "full" in p.stderr
    assert {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir()} == before


def test_a_tasks_material_object_stays_in_the_master_and_changes_nothing():
    import pickle

    from granwork.evolution.parallel import evaluate_tasks
    from granwork.system.material import from_dict
    from granwork.system.model import model_for
    d = {"stiffness": [1.0 + 0.3 * i for i in range(30)], "input1": 7, "input2": 20, "rows": 5, "cols": 6}
    model = model_for("accurate").to_dict()
    plain = Task(d, model, (10.0, 20.0), "linear")
    built = Task(d, model, (10.0, 20.0), "linear", from_dict(d))
    assert pickle.loads(pickle.dumps(built)).built is None  # a worker makes its own from the dict
    a, b = evaluate_tasks([plain, plain]), evaluate_tasks([built, built])
    assert [r["gains"] for r in a] == [r["gains"] for r in b] and a[0]["status"] == "ok"


def test_a_task_made_from_its_material_alone_sends_the_dictionary_and_changes_nothing():
    # the loop hands a serial runner only the Material (no dictionary); another process gets the
    # dictionary made from it, the one the loop made before
    import pickle

    from granwork.evolution.parallel import evaluate_tasks, material_dict
    from granwork.system.material import from_dict
    from granwork.system.model import model_for
    d = {"stiffness": [1.0 + 0.3 * i for i in range(30)], "input1": 7, "input2": 20, "rows": 5, "cols": 6}
    m = from_dict(d)
    model = model_for("accurate").to_dict()
    lone = Task(None, model, (10.0, 20.0), "linear", m)
    assert lone.material_dict() == d == material_dict(m) and list(material_dict(m)) == list(d)
    sent = pickle.loads(pickle.dumps(lone))
    assert sent.material == d and sent.built is None and sent == Task(d, model, (10.0, 20.0), "linear")
    a, b = evaluate_tasks([Task(d, model, (10.0, 20.0), "linear")] * 2), evaluate_tasks([lone, lone])
    assert [r["gains"] for r in a] == [r["gains"] for r in b] == [r["gains"] for r in evaluate_tasks([sent] * 2)]
    assert a[0]["status"] == "ok"
