"""The evolution master's fast paths give exactly what the plain ones give: JSON text made from
per-individual fragments, vectorised scoring, run.h5 written several generations at once, the
checkpoint written in a thread."""
import json
import math

import h5py
import numpy as np
import pytest

from granwork.bench.speed import SyntheticRunner
from granwork.evolution import afpo, runstore
from granwork.evolution.experiment import from_dict as experiment_from_dict
from granwork.evolution.loop import Evolution, _tail_text, material_texts
from granwork.evolution.runstore import RunFolder, dumps
from granwork.measure import objectives as objmod
from granwork.system.material import Material, from_dict

SPACES = [afpo.GenomeSpace(), afpo.GenomeSpace(rows=10, cols=10, evolve_omega=True, evolve_phase=True, evolve_output=True),
          afpo.GenomeSpace(rows=4, cols=7, source=2, output=25), afpo.GenomeSpace(evolve_phase=True, source=4),
          afpo.GenomeSpace(evolve_omega=True, output=20)]


def plain_texts(m):
    d = m.to_dict()
    return dumps(d), dumps(d | {"rows": m.rows, "cols": m.cols}), afpo.genome_key(m)


@pytest.mark.parametrize("space", SPACES)
def test_material_texts_are_the_json_of_the_material(space):
    rng = np.random.default_rng(7)
    for i in range(100):
        m = afpo.random_genome(space, rng)
        m = afpo.mutate(m, space, rng) if i % 2 else m
        again = from_dict(m.to_dict() | {"rows": m.rows, "cols": m.cols})  # as resume reads it back
        assert material_texts(m) == plain_texts(m) == material_texts(again)


def test_material_texts_fall_back_to_json_for_other_values():
    m = Material(tuple([2] * 30), 0, 1, omega=np.float64(10.0))  # ints and a numpy scalar: json decides
    assert material_texts(m) == plain_texts(m)
    assert json.loads(material_texts(m)[0])["stiffness"] == [2.0] * 30


def plain_tail(r, objectives, gains):
    g = [[None if math.isnan(v) else float(v) for v in row] for row in gains]
    return dumps({"status": r["status"], "reason": r["reason"], "engine": r["engine"],
                  "objectives": [float(v) for v in objectives], "gains": g,
                  "error_estimate": r.get("error_estimate")})[1:-1]


def test_tail_text_is_the_json_of_the_record_tail():
    rng = np.random.default_rng(3)
    for i in range(500):
        k = int(rng.integers(1, 4))
        gains = rng.uniform(0, 1.3, (k, 4))
        if i % 5 == 0:
            gains[rng.random((k, 4)) < 0.3] = np.nan
        if i % 7 == 0:
            gains[:] = np.nan
        objectives = np.round(rng.uniform(0, 1, k), 2) if i % 3 else np.full(k, 1e9)
        r = {"status": "ok" if i % 3 else "failed", "reason": [None, 'a "quoted" reason \u00e9\n'][i % 2],
             "engine": "linear"}
        if i % 4:
            r["error_estimate"] = [float(rng.uniform(0, 1)), None, 1][i % 3]  # 1: an int, json's way
        assert _tail_text(r, objectives, gains) == plain_tail(r, objectives, gains)
    with pytest.raises(ValueError):  # what json refuses is refused the same way
        _tail_text({"status": "ok", "reason": None, "engine": "linear"}, np.array([np.inf]), np.zeros((1, 4)))


def test_score_many_is_score_row_by_row():
    rng = np.random.default_rng(0)
    objectives = objmod.parse_objectives(["nand@10", "xor@20", "nand"])
    gains, omegas = [], []
    for i in range(2000):
        w = [None, 5.0, 7.5][i % 3]
        if i % 19 == 0:
            gains.append(None)
        else:
            g = {10.0: rng.uniform(-0.2, 1.3, 4).round(int(rng.integers(1, 6))).tolist(),
                 20.0: rng.uniform(0, 1.2, 4).tolist()}
            g[w if w is not None else 10.0] = rng.uniform(0, 1, 4).round(3).tolist()
            if i % 23 == 0:
                g[20.0][1] = float("nan")
            gains.append(g)
        omegas.append(w)
    for decimals in (2, None, 3):
        values, g = objmod.score_many(objectives, gains, omegas, 10.0, decimals)
        for i, (gi, w) in enumerate(zip(gains, omegas)):
            a, b = objmod.score(objectives, None if gi is None else {k: np.asarray(v) for k, v in gi.items()},
                                w, 10.0, decimals)
            assert np.array_equal(a, values[i]) and np.array_equal(b, g[i], equal_nan=True)


def small_run(tmp_path, generations=4, population=12, objectives=("nand@10", "nand@20"), fitness="tiebreak"):
    exp = experiment_from_dict({"name": "t", "seed": 3, "population": population, "generations": generations,
                                "objectives": list(objectives), "engine": "linear",
                                "selection": {"fitness": fitness, "fill": "fronts"}})
    folder = RunFolder(tmp_path / "run")
    folder.create()
    evo = Evolution(exp, folder, SyntheticRunner(30, 1), stream=None)
    return evo, folder


def test_journal_and_checkpoint_text_are_the_json_of_records_and_state(tmp_path):
    evo, folder = small_run(tmp_path)
    seen = []
    base = evo._journal_line

    def journal_line(pool, gen):
        line = base(pool, gen)
        record = {"generation": gen["generation"], "pool": [i.record() for i in pool]} | gen  # the old order
        assert line == (dumps(record) + "\n").encode()
        seen.append(gen["generation"])
        return line
    evo._journal_line = journal_line
    evo.start()
    evo.run()
    assert seen == list(range(5))
    assert folder.checkpoint_path.read_text() == evo.state_json() == dumps(evo.state())
    # a replaced result (auto's MD confirmation) is written anew, not from the old fragments
    ind = evo.population[0]
    ind.record_json(), ind.state_json()
    ind.result = dict(ind.result, engine="lammps", error_estimate=0.5)
    ind.objectives = ind.objectives + 0.25
    assert ind.record_json() == dumps(ind.record()) and ind.state_json() == dumps(ind.state())
    assert '"engine":"lammps"' in ind.record_json() and '"engine":"lammps"' in ind.state_json()


def content(path):
    with h5py.File(path, "r") as f:
        out = {}
        f.visititems(lambda name, obj: out.__setitem__(name, obj[...]) if isinstance(obj, h5py.Dataset) else None)
    return out


def test_generations_written_together_equal_one_by_one_and_the_journal_rebuild(tmp_path):
    evo, folder = small_run(tmp_path, generations=5)
    evo.start()
    evo.run()
    gens = folder.read_journal(evo.journal_bytes)
    one = tmp_path / "one.h5"
    runstore.init_results(one, evo.header())
    for gen in gens:
        runstore.append_results(one, gen, evo.k, evo.n)
    together = tmp_path / "together.h5"
    runstore.init_results(together, evo.header())
    items = [(gen, runstore._columns(gen, evo.k, evo.n), np.array([r["seconds"] for r in gen["pool"]]))
             for gen in gens]
    runstore.append_generations(together, items[:1], evo.k)
    runstore.append_generations(together, items[1:4], evo.k)
    runstore.append_generations(together, items[4:], evo.k)
    a, b, run = content(one), content(together), content(folder.results_path)
    assert a.keys() == b.keys() == run.keys()
    for key in a:
        if key.startswith("timing"):
            continue
        for other in (b, run):
            if a[key].dtype.kind == "f":
                assert np.array_equal(a[key], other[key], equal_nan=True), key
            else:
                assert np.array_equal(a[key], other[key]), key


def test_durability_writes_in_order_and_hands_errors_to_the_master(tmp_path):
    folder = RunFolder(tmp_path / "run")
    folder.create()
    folder.journal_path.write_bytes(b"")
    order = []
    folder.on_event = lambda point, g: order.append((point, g))
    d = runstore.Durability(folder)
    for g in range(5):
        folder.append_journal_line(f"{g}\n".encode(), g, sync=False)
        d.submit(dumps({"generation": g}), g)
    d.wait()
    assert json.loads(folder.checkpoint_path.read_text()) == {"generation": 4}
    assert [g for point, g in order if point == "checkpoint"] == [0, 1, 2, 3, 4]

    def full(point, g):
        if point == "checkpoint" and g == 5:
            raise OSError(28, "No space left on device")
    folder.on_event = full
    d.submit(dumps({"generation": 5}), 5)
    with pytest.raises(OSError, match="No space"):
        d.wait()
    assert json.loads(folder.checkpoint_path.read_text()) == {"generation": 4}  # the one before stands
    d.submit(dumps({"generation": 6}), 6)
    d.close()
    assert json.loads(folder.checkpoint_path.read_text()) == {"generation": 6}
    assert d._thread is None


def test_remembered_stiffness_texts_keep_types_and_signs_apart():
    # 2 == 2.0 and 0.0 == -0.0 are one dict key each, but json writes them differently
    for values in ([2.0] * 30, [2] * 30, [0.0] * 15 + [-0.0] * 15, [-0.0] * 15 + [0.0] * 15, [2.0] * 29 + [2]):
        m = Material(tuple(values), 0, 1)
        assert material_texts(m) == plain_texts(m)


def test_rows_waiting_for_run_h5_keep_the_values_of_their_generation(tmp_path, monkeypatch):
    # run.h5's columns are made at the append, generations after their rows were journaled: a
    # member's age, flags and (auto's MD confirmation) result change meanwhile, and its rows
    # must still say what the journal says
    from granwork.evolution import loop
    monkeypatch.setattr(loop, "H5_BATCH_SECONDS", float("inf"))
    evo, folder = small_run(tmp_path, generations=6)
    evo.start()
    for g in range(6):
        evo.step()
        ind = evo.population[g % len(evo.population)]
        ind.result = dict(ind.result, engine="lammps", error_estimate=0.25)  # as _confirm replaces it
        evo._score_all([ind])
        ind.objectives = ind.objectives + 0.5
    evo.flush()
    assert len(evo._h5_pending) == 0
    rebuilt = tmp_path / "rebuilt.h5"
    runstore.rebuild_results(rebuilt, evo.header(), folder.read_journal(evo.journal_bytes), evo.k, evo.n)
    a, b = content(folder.results_path), content(rebuilt)
    assert a.keys() == b.keys()
    for key in a:
        if not key.startswith("timing"):
            assert np.array_equal(a[key], b[key], equal_nan=a[key].dtype.kind == "f"), key
    assert np.array_equal(a["timing/seconds"], b["timing/seconds"])
