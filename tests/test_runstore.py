"""Run folder pieces: atomic checkpoint, journal truncation, run.h5 append equals rebuild."""
import json

import h5py
import numpy as np
import pytest

from granwork.evolution import runstore
from granwork.evolution.runstore import RunFolder


def _gen(g, k=2, n=30):
    pool = []
    for i in range(3):
        pool.append({"id": 3 * g + i, "parent": -1 if g == 0 else 3 * (g - 1), "clade": i, "age": g,
                     "material": {"stiffness": [1.0 + 0.1 * i] * n, "input1": 0, "input2": 1},
                     "output": 27, "selected": i < 2, "rank": i, "pareto": i == 0, "evaluated": i != 1,
                     "status": "ok" if i < 2 else "failed", "reason": None, "engine": "linear",
                     "objectives": [0.5 - 0.1 * i, 0.4] if i < 2 else [1e9, 1e9],
                     "gains": [[1.0, 1.0, 1.0, 0.1]] * k if i < 2 else [[None] * 4] * k, "seconds": 0.01})
    return {"generation": g, "pool": pool, "seconds": 0.1, "evaluations": 3 * g, "failures": g,
            "cache_hits": 0}


HEADER = {"experiment": {"name": "t"}, "execution": {"runner": "serial"}, "model": {},
          "objectives": ["nand@10", "nand@20"], "seed": 1, "granwork_version": "0", "lammps_version": "x"}


def test_append_then_read(tmp_path):
    path = tmp_path / "run.h5"
    runstore.init_results(path, HEADER)
    for g in range(3):
        runstore.append_results(path, _gen(g), 2, 30)
    run = runstore.Run(path)
    assert run.generations_done == 2 and run.objectives == ["nand@10", "nand@20"]
    assert run.ind["stiffness"].shape == (9, 30) and run.ind["gains"].shape == (9, 2, 4)
    assert list(run.rows(1)) == [3, 4]  # selected rows of generation 1
    assert np.isnan(run.ind["gains"][2]).all()
    assert run.best[0].tolist() == [0.4, 0.4] and run.mean[0].tolist() == pytest.approx([0.45, 0.4])
    assert run.material(4) == {"stiffness": [1.1] * 30, "input1": 0, "input2": 1}


def test_rebuild_equals_append(tmp_path):
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    runstore.init_results(a, HEADER)
    gens = [_gen(g) for g in range(4)]
    for g in gens:
        runstore.append_results(a, g, 2, 30)
    b.write_bytes(b"torn garbage")
    runstore.rebuild_results(b, HEADER, gens, 2, 30)
    with h5py.File(a) as fa, h5py.File(b) as fb:
        names = []
        fa.visit(names.append)
        for n in names:
            if isinstance(fa[n], h5py.Dataset):
                assert np.array_equal(fa[n][...], fb[n][...], equal_nan=fa[n].dtype.kind == "f"), n


def test_journal_truncated_to_checkpointed_length(tmp_path):
    folder = RunFolder(tmp_path)
    n1 = folder.append_journal(_gen(0))
    folder.append_journal(_gen(1))
    with open(folder.journal_path, "ab") as f:
        f.write(b'{"generation": 2, "pool": [')  # a torn line
    gens = folder.read_journal(n1)
    assert [g["generation"] for g in gens] == [0]
    assert folder.journal_path.stat().st_size == n1


def test_checkpoint_replaced_atomically(tmp_path, monkeypatch):
    folder = RunFolder(tmp_path)
    folder.write_checkpoint({"generation": 1, "x": [1, 2]})
    assert folder.read_checkpoint() == {"generation": 1, "x": [1, 2]}

    def boom(*a):
        raise OSError("disk gone")
    monkeypatch.setattr(runstore.os, "replace", boom)
    with pytest.raises(OSError):
        folder.write_checkpoint({"generation": 2})
    assert folder.read_checkpoint()["generation"] == 1  # the old one is intact


def test_no_nan_or_pickle_in_json():
    with pytest.raises(ValueError):
        runstore.dumps({"v": float("nan")})
    assert json.loads(runstore.dumps({"v": np.int64(3), "a": np.arange(2)})) == {"v": 3, "a": [0, 1]}


def test_writable_problem(tmp_path):
    assert RunFolder(tmp_path / "new" / "deeper").writable_problem() is None
    assert not (tmp_path / "new").exists()  # checking creates nothing
    (tmp_path / "f").write_text("")
    assert "not a folder" in RunFolder(tmp_path / "f" / "run").writable_problem()


def test_check_resumable_reads_only_and_names_the_damage(tmp_path):
    folder = RunFolder(tmp_path)
    with pytest.raises(runstore.ResumeError, match="no checkpoint.json"):
        folder.check_resumable()
    nbytes = 0
    for g in range(2):
        nbytes = folder.append_journal(_gen(g))
    state = {"format": runstore.FORMAT, "version": runstore.FORMAT_VERSION, "experiment": {}, "generation": 1,
             "next_id": 6, "rng": {}, "counters": {"evaluations": 3, "failures": 1, "cache_hits": 0},
             "journal_bytes": nbytes, "population": []}
    folder.write_checkpoint(state)
    assert folder.check_resumable()["generation"] == 1
    with open(folder.journal_path, "ab") as f:
        f.write(b'{"generation": 2, "po')  # a torn line past the checkpoint is fine (resume drops it)
    assert folder.check_resumable()["generation"] == 1
    journal = folder.journal_path.read_bytes()
    for damage, message in [
        (lambda: folder.write_checkpoint(state | {"generation": 2}), "holds generations 0-1"),
        (lambda: folder.write_checkpoint(state | {"journal_bytes": nbytes - 3}), "do not end a line"),
        (lambda: folder.write_checkpoint(state | {"journal_bytes": 10 ** 6}), "shorter"),
        (lambda: folder.write_checkpoint(state | {"counters": {}}), "counters.evaluations"),
        (lambda: folder.write_checkpoint(state | {"version": 99}), "format version"),
        (lambda: folder.checkpoint_path.write_text("{"), "not valid JSON"),
        (lambda: folder.journal_path.write_bytes(b"x" * (nbytes - 1) + b"\n"), "line 1 is not valid JSON"),
    ]:
        folder.write_checkpoint(state)
        folder.journal_path.write_bytes(journal)
        damage()
        before = (folder.checkpoint_path.read_bytes(), folder.journal_path.read_bytes())
        with pytest.raises(runstore.ResumeError, match=message):
            folder.check_resumable()
        assert (folder.checkpoint_path.read_bytes(), folder.journal_path.read_bytes()) == before


def test_on_event_is_called_at_every_writing_moment(tmp_path):
    """The seam the crash tests kill through (tests/faults.py): each moment in EVENTS that the
    folder's own writing reaches is reported with its generation; "evaluating" is the loop's."""
    seen = []
    folder = RunFolder(tmp_path, on_event=lambda point, g: seen.append((point, g)))
    folder.append_journal(_gen(0))
    folder.write_checkpoint({"generation": 0})
    runstore.init_results(folder.results_path, HEADER)
    runstore.append_results(folder.results_path, _gen(0), 2, 30, folder.on_event)
    runstore.rebuild_results(folder.results_path, HEADER, [_gen(0), _gen(1)], 2, 30, folder.on_event)
    assert "not empty" in folder.writable_problem()  # it probed first
    assert seen == [("journal", 0), ("checkpoint", 0), ("h5", 0), ("h5", 0), ("rebuild", 0), ("h5", 1),
                    ("rebuild", 1), ("probe", -1)]
    assert {p for p, _ in seen} | {"evaluating"} == set(runstore.EVENTS)
    seen.clear()
    RunFolder(tmp_path).append_journal(_gen(1))  # the default does nothing
    assert seen == []


def test_probe_failing_as_on_a_full_disk(tmp_path):
    import errno

    def full(point, g):
        if point == "probe":
            raise OSError(errno.ENOSPC, "No space left on device")
    assert "is full (No space left on device" in RunFolder(tmp_path / "run", on_event=full).writable_problem()
    assert list(tmp_path.iterdir()) == []  # the probe file is removed


def test_population_mean_leaves_out_refused_members():
    # [selection] max_error_estimate refuses a member that ran (status ok) by giving it a failure's
    # objectives; the population mean is over the others (one refused member made it 2e7)
    from granwork.evolution.runstore import generation_stats
    from granwork.measure.score import WORST
    pool = [{"selected": True, "status": "ok", "objectives": [0.1]},
            {"selected": True, "status": "ok", "objectives": [WORST]},
            {"selected": True, "status": "failed", "objectives": [WORST]},
            {"selected": True, "status": "ok", "objectives": [0.3]},
            {"selected": False, "status": "ok", "objectives": [0.0]}]
    best, mean = generation_stats({"pool": pool}, 1)
    assert best[0] == 0.1 and mean[0] == pytest.approx(0.2)
