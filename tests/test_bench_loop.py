"""granwork bench loop: the evolution master's time per generation, synthetic evaluations."""
import json

import numpy as np
import pytest

from granwork import cli
from granwork.bench import speed as bench


def test_loop_rows_for_every_configuration(capsys):
    assert cli.main(["bench", "loop", "--populations", "6", "12", "--objectives", "1", "3",
                     "--generations", "2", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(r["population"], r["objectives"]) for r in rows] == [(6, 1), (12, 1), (6, 3), (12, 3)]
    for r in rows:
        assert 0 < r["select_median_s"] < r["median_s"]
        assert r["q25_s"] <= r["median_s"] <= r["q75_s"]
        parts = ("scoring_s", "journal_s", "h5_append_s", "checkpoint_s", "other_s")
        assert all(r[key] > 0 for key in parts)
        assert r["disk_wait_s"] >= 0


def test_master_cpu_leaves_out_the_evaluations_cpu_not_their_wall_time(monkeypatch):
    # evaluations that wait (a loaded machine, a worker) take wall time without this process's CPU:
    # the CPU column once subtracted their wall time, and "other" went negative under load
    import time

    base = bench.SyntheticRunner.map

    def waiting(self, tasks):
        out = base(self, tasks)
        t0 = time.perf_counter()
        time.sleep(0.05)
        self.seconds_in_map += time.perf_counter() - t0
        return out
    monkeypatch.setattr(bench.SyntheticRunner, "map", waiting)
    (row,) = bench.loop(populations=(6,), objectives=(1,), generations=2)
    assert row["cpu_mean_s"] > 0 and row["other_s"] > 0


def test_synthetic_runner_is_deterministic_and_gives_gains_for_every_omega():
    from granwork.evolution.parallel import Task
    task = Task({"stiffness": [float(v) for v in np.linspace(1, 10, 30)], "input1": 0, "input2": 1,
                 "rows": 5, "cols": 6}, {}, (10.0, 20.0), "linear")
    a = bench.SyntheticRunner(30, seed=4).map([task])[0]
    b = bench.SyntheticRunner(30, seed=4).map([task])[0]
    assert a == b and a["status"] == "ok" and set(a["gains"]) == {10.0, 20.0}
    assert all(len(g) == 4 and all(0.0 < v < 1.2 for v in g) for g in a["gains"].values())


@pytest.mark.parametrize("args", [["--objectives", "4"], ["--populations", "1"], ["--generations", "1"],
                                  ["--fill", "best"]])
def test_loop_bad_options_refused(args, capsys):
    with pytest.raises(SystemExit) as err:
        cli.main(["bench", "loop", *args])
    assert err.value.code == 2


def test_versus_batch_times_a_run_and_its_evaluations(capsys):
    assert cli.main(["bench", "loop", "--populations", "4", "--objectives", "1", "--generations", "2",
                     "--versus-batch", "3", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(rows) == 2
    v = rows[1]
    assert v["generations"] == 3 and v["population"] == 50
    # generation 0's 50 random materials and at most 50 new ones (49 offspring, the newcomer) a generation
    assert 50 < v["evaluations"] <= 50 + 3 * 50
    assert 0 < v["in_map_s"] < v["run_s"] and v["batch_s"] > 0
    assert v["ratio"] == pytest.approx(v["run_s"] / v["batch_s"])
