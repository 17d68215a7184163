"""granwork against data nobody here wrote: the published simulator's fitness, gains and FIRE.

Tolerances are the issue's: |F - recorded| <= 0.01 for >= 95 of the 100 published materials
(we get all 100 exactly); gains within 1% (0.005 absolute below 0.5) at omega 10 and 20 (we get
< 1e-5 relative); relaxed positions within 1e-12 of the published FIRE.
"""
import numpy as np
import pytest

from conftest import reference
from granwork.md.engine import LammpsEngine
from granwork.evaluation import evaluate
from granwork.system.material import from_dict
from granwork.system.model import model_for

PUBLISHED = model_for("published")


@pytest.fixture(scope="module")
def engine():
    e = LammpsEngine()
    yield e
    e.close()


def test_published_fitness_of_100_materials(engine):
    diffs = []
    for seed in (1, 2):
        for entry in reference(f"single_nand_seed{seed}.json")["materials"]:
            ev = evaluate(from_dict(entry), PUBLISHED, [10.0], engine)
            assert ev.ok, ev.reason
            diffs.append(abs(ev.fitness(10.0) - entry["fitness"]))
    diffs = np.array(diffs)
    assert len(diffs) == 100
    assert np.sum(diffs <= 0.01 + 1e-12) >= 95
    assert np.max(diffs) < 1e-9  # in fact every recorded fitness is reproduced exactly


def test_published_gains_at_omega_10_and_20(engine):
    data = reference("reference_gains.json")
    for entry in data["materials"]:
        ev = evaluate(from_dict(entry), PUBLISHED, [10.0, 20.0], engine)
        assert ev.ok, ev.reason
        for w in (10.0, 20.0):
            ref = np.array(entry["gains"][f"{w:g}"])
            got = ev.gains[w]
            tol = np.where(ref < 0.5, 0.005, 0.01 * ref)
            assert np.all(np.abs(got - ref) <= tol), (w, got, ref)
            # the recorded gains carry 6 decimals; we agree to that precision
            assert np.max(np.abs(got - ref)) < 2e-6


def test_reference_material_of_reference_md(engine, best_seed1):
    ev = evaluate(from_dict(best_seed1), PUBLISHED, [10.0], engine)
    assert np.round(ev.gains[10.0], 4).tolist() == [1.0355, 1.1536, 0.8584, 0.1533]
    assert ev.fitness(10.0) == 0.15


def test_relaxation_matches_published_fire(engine):
    data = reference("relaxed_positions.json")
    for entry in data["materials"]:
        m = from_dict({"stiffness": entry["stiffness"], "input1": 0, "input2": 1})
        assert m.lattice.diameter == pytest.approx(data["diameter"], rel=1e-15)
        run = engine.relax(m, PUBLISHED)
        ref = np.column_stack([entry["x"], entry["y"]])
        dx = (run.relaxed[:, 0] - ref[:, 0] + m.lattice.lx / 2) % m.lattice.lx - m.lattice.lx / 2
        assert np.max(np.abs(dx)) < 1e-12
        assert np.max(np.abs(run.relaxed[:, 1] - ref[:, 1])) < 1e-12
