"""One writer per run folder: a second ``granwork evolve`` into a live run is refused in one line
naming the process that writes it (exit 2, nothing written); a writer killed with SIGKILL leaves
no lock that blocks ``--resume``."""
import json
import os
import re
import signal
import socket
import subprocess
import time

import pytest

from granwork import cli
from granwork.evolution.runstore import LOCK, RunFolder, RunLocked
from test_evolve import SMALL, content, evolve, granwork_cmd, same


def _files(folder):
    return {p.name: p.read_bytes() for p in folder.iterdir()}


def _refusal(pid, run="run"):
    return re.compile(rf"granwork: error: {re.escape(str(run))}: is being written by process {pid} on "
                      rf"{re.escape(socket.gethostname())} \(since [0-9: -]+; wait for it to end, .*\)\n")


# --- the lock itself --------------------------------------------------------------------------

def test_second_lock_is_refused_naming_the_holder_and_freed_by_unlock(tmp_path):
    a, b = RunFolder(tmp_path), RunFolder(tmp_path)
    a.lock()
    holder = json.loads((tmp_path / LOCK).read_text())
    assert holder["pid"] == os.getpid() and holder["host"] == socket.gethostname()
    with pytest.raises(RunLocked, match=f"is being written by process {os.getpid()} on "):
        b.lock()  # flock is per open file: a second open in this process conflicts like another process
    assert not b.locked
    a.unlock()
    assert not (tmp_path / LOCK).exists()
    b.lock()
    assert b.locked
    b.unlock()


def test_lock_taken_on_a_removed_file_is_not_a_lock(tmp_path, monkeypatch):
    """A takes the lock; B opens .lock; A unlocks (removing the file) and C locks a new .lock;
    then B's flock succeeds, on the removed file: B must see that and be refused by C's lock."""
    a, b, c = RunFolder(tmp_path), RunFolder(tmp_path), RunFolder(tmp_path)
    a.lock()
    real_open = os.open
    state = {"first": True}

    def open_then_race(path, flags, *rest):
        fd = real_open(path, flags, *rest)
        if state["first"] and str(path).endswith(LOCK):
            state["first"] = False
            a.unlock()
            c.lock()
        return fd
    monkeypatch.setattr(os, "open", open_then_race)
    with pytest.raises(RunLocked, match=f"process {os.getpid()}"):
        b.lock()
    monkeypatch.undo()
    assert c.locked and not b.locked
    c.unlock()


def test_cli_refuses_a_locked_run_in_one_line_and_writes_nothing(tmp_path, capsys):
    run = tmp_path / "run"
    assert cli.main(["evolve", *SMALL, "--generations", "1", "--out", str(run)]) == 0
    capsys.readouterr()
    holder = RunFolder(run)
    holder.lock()
    before = _files(run)
    try:
        assert cli.main(["evolve", "--resume", str(run), "--generations", "2"]) == 2
        assert _refusal(os.getpid(), run).fullmatch(capsys.readouterr().err)
        assert cli.main(["evolve", *SMALL, "--out", str(run)]) == 2  # a fresh start into it, too
        assert _refusal(os.getpid(), run).fullmatch(capsys.readouterr().err)
        assert _files(run) == before
    finally:
        holder.unlock()
    assert cli.main(["evolve", "--resume", str(run), "--generations", "2"]) == 0
    assert not (run / LOCK).exists()  # a finished writer leaves no lock file


def test_fresh_start_refused_before_the_first_checkpoint(tmp_path, capsys):
    """A start still in generation 0 has only its own files in the folder (which a start killed
    there leaves too, and a new start clears): the lock, not the files, tells a live one."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "journal.jsonl").write_bytes(b"")
    (run / "evolve.log").write_text("start\n")
    holder = RunFolder(run)
    holder.lock()
    before = _files(run)
    try:
        assert cli.main(["evolve", *SMALL, "--out", str(run)]) == 2
        assert _refusal(os.getpid(), run).fullmatch(capsys.readouterr().err)
        assert _files(run) == before
    finally:
        holder.unlock()
    assert cli.main(["evolve", *SMALL, "--generations", "1", "--out", str(run)]) == 0  # a dead start: cleared


# --- live and killed writers (subprocesses) ---------------------------------------------------

@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("ref")
    evolve(SMALL + ["--out", "run"], d)
    return d / "run"


def _start_slow_writer(tmp_path, release):
    """``granwork evolve`` that stops before generation 3's evaluations until ``release`` exists."""
    env = dict(os.environ, GRANWORK_FAULT_EVOLVE=f"evaluating@3:wait={release}")
    p = subprocess.Popen([*granwork_cmd(True), "evolve", *SMALL, "--out", "run"], cwd=tmp_path, env=env,
                         stderr=subprocess.PIPE, text=True)
    ck = tmp_path / "run" / "checkpoint.json"
    deadline = time.time() + 60
    while time.time() < deadline and p.poll() is None:
        if ck.exists() and json.loads(ck.read_text())["generation"] == 2:
            return p
        time.sleep(0.05)
    p.kill()
    raise AssertionError(f"the writer did not reach generation 2: {p.communicate()[1]}")


def test_second_writer_of_a_live_run_is_refused_and_the_run_is_unharmed(reference, tmp_path):
    release = tmp_path / "release"
    p = _start_slow_writer(tmp_path, release)
    try:
        run = tmp_path / "run"
        before = _files(run)
        assert json.loads(before[LOCK])["pid"] == p.pid
        for args in (["--resume", "run"], ["--resume", "run", "--generations", "8"], [*SMALL, "--out", "run"]):
            r = evolve(args, tmp_path, check=False)
            assert r.returncode == 2, r.stderr
            assert _refusal(p.pid).fullmatch(r.stderr), r.stderr
            assert _files(run) == before
        release.touch()
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    same(content(reference / "run.h5"), content(run / "run.h5"))
    assert not (run / LOCK).exists()


def test_sigkilled_writer_does_not_block_resume(reference, tmp_path):
    p = _start_slow_writer(tmp_path, tmp_path / "never")
    run = tmp_path / "run"
    os.kill(p.pid, signal.SIGKILL)
    p.communicate(timeout=30)
    assert p.returncode == -signal.SIGKILL
    assert json.loads((run / LOCK).read_text())["pid"] == p.pid  # its file stays; its flock went with it
    evolve(["--resume", "run"], tmp_path)
    same(content(reference / "run.h5"), content(run / "run.h5"))
    assert not (run / LOCK).exists()


def test_under_mpiexec_rank_0_holds_the_lock(reference, tmp_path):
    from test_evolve import VENV_BIN
    release = tmp_path / "release"
    env = dict(os.environ, GRANWORK_FAULT_EVOLVE=f"evaluating@3:wait={release}")
    p = subprocess.Popen([str(VENV_BIN / "mpiexec"), "-n", "3", *granwork_cmd(True), "evolve", *SMALL, "--out", "run"],
                         cwd=tmp_path, env=env, stderr=subprocess.PIPE, text=True)
    run = tmp_path / "run"
    try:
        deadline = time.time() + 90
        while time.time() < deadline and p.poll() is None:
            ck = run / "checkpoint.json"
            if ck.exists() and json.loads(ck.read_text())["generation"] == 2:
                break
            time.sleep(0.05)
        pid = json.loads((run / LOCK).read_text())["pid"]
        environ = dict(kv.split("=", 1) for kv in open(f"/proc/{pid}/environ").read().split("\0") if "=" in kv)
        rank = next(environ[k] for k in ("PMI_RANK", "OMPI_COMM_WORLD_RANK", "PMIX_RANK") if k in environ)
        assert rank == "0"
        r = evolve(["--resume", "run"], tmp_path, check=False)
        assert r.returncode == 2 and _refusal(pid).fullmatch(r.stderr), r.stderr
        release.touch()
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    same(content(reference / "run.h5"), content(run / "run.h5"))
