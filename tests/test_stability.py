"""Stress tests of numerical stability: every case gives finite gains or a failure with its reason.

Short runs (2,000 samples) keep the default set fast; the long sweep is behind -m slow.
"""

import numpy as np
import pytest

from granwork.md.engine import LammpsEngine
from granwork.errors import InputError
from granwork.evaluation import evaluate, make_engine
from granwork.system.geometry import Lattice
from granwork.system.material import from_dict
from granwork.system.model import model_for, stability_limit, validate

SHORT = dict(steps=2000)


def material(k, rows=5, cols=6, i1=0, i2=16):
    return from_dict({"stiffness": [float(v) for v in k], "input1": i1, "input2": i2, "rows": rows, "cols": cols})


CHECKER = [1 if (i // 6 + i % 6) % 2 else 10 for i in range(30)]


@pytest.fixture(scope="module")
def engine():
    e = LammpsEngine()
    yield e
    e.close()


def assert_sane(ev):
    if ev.ok:
        for g in ev.gains.values():
            assert np.all(np.isfinite(g)) and np.all(g >= 0)
    else:
        assert ev.reason and "\n" not in ev.reason


@pytest.mark.parametrize("k", [[1] * 30, [10] * 30, CHECKER, [1 if i % 2 else 10 for i in range(30)]],
                         ids=["all1", "all10", "checker", "stripes"])
@pytest.mark.parametrize("engine_name", ["lammps", "linear"])
def test_stiffness_extremes(k, engine_name):
    ev = evaluate(material(k), model_for("published", **SHORT), [10.0], make_engine(engine_name))
    assert ev.ok, ev.reason
    assert_sane(ev)


def test_amplitudes_from_linear_to_contacts_opening(engine):
    m = material(CHECKER)
    gains = {}
    for a in (1e-4, 1e-3, 3e-3, 1e-2, 3e-2):
        ev = evaluate(m, model_for("published", amplitude=a, **SHORT), [10.0], engine)
        assert_sane(ev)
        if ev.ok:
            gains[a] = ev.gains[10.0]
    # in the linear regime the gains do not depend on the amplitude
    assert np.allclose(gains[1e-4], gains[1e-3], rtol=2e-2)
    assert 3e-2 not in gains  # disks fly apart: a failure with its reason, not a number


def test_frequencies_up_to_beyond_the_highest_mode(engine):
    m = material(CHECKER)
    with pytest.raises(InputError, match="whole period"):
        validate(model_for("published", **SHORT), m.lattice, [1.0])  # 2.6 time units recorded
    for w in (1.0, 10.0, 60.0, 150.0, 400.0):
        model = model_for("published", steps=6000 if w < 3 else 2000)
        validate(model, m.lattice, [w])
        ev = evaluate(m, model, [w], engine)
        assert ev.ok, (w, ev.reason)
        assert_sane(ev)
    # far above every mode the packing cannot follow
    assert np.all(ev.gains[400.0] < 1e-3)


def test_time_step_up_to_and_past_the_stability_limit(engine):
    lat = Lattice(5, 6)
    limit = stability_limit(lat, "published", "harmonic", 1.0)
    assert 0.02 < limit < 0.03  # D/4: the published D/40 has a factor 10 margin
    m = material([10] * 30)
    ok = evaluate(m, model_for("published", dt=0.5 * limit, steps=2000), [10.0], engine)
    assert ok.ok, ok.reason
    edge = evaluate(m, model_for("published", dt=0.995 * limit, steps=2000), [10.0], engine)
    assert_sane(edge)
    with pytest.raises(InputError, match="stability limit"):
        validate(model_for("published", dt=1.01 * limit), lat, [10.0])


def test_a_failure_does_not_stop_a_batch(engine):
    mats = [material(CHECKER), material([10] * 30), material(CHECKER)]
    models = [model_for("published", **SHORT), model_for("published", amplitude=3e-2, **SHORT),
              model_for("published", **SHORT)]
    evs = [evaluate(m, mod, [10.0], engine) for m, mod in zip(mats, models)]
    assert [e.status for e in evs] == ["ok", "failed", "ok"]
    assert np.array_equal(evs[0].gains[10.0], evs[2].gains[10.0])


def test_growth_detector():
    from granwork.md.engine import SimulationFailed, _check_growth
    t = np.arange(1000)
    _check_growth(np.sin(t / 5.0)[None] * 1e-4)
    _check_growth((np.exp(-t / 300) * np.sin(t / 5.0))[None] * 1e-4)
    with pytest.raises(SimulationFailed, match="energy growth"):
        _check_growth((np.exp(t / 200) * np.sin(t / 5.0))[None] * 1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("side", [10, 20])
def test_large_lattices(engine, side):
    rng = np.random.default_rng(side)
    m = material(np.round(rng.uniform(1, 10, side * side), 1), side, side, 0, 1)
    for name in ("lammps", "linear"):
        ev = evaluate(m, model_for("published"), [10.0], engine if name == "lammps" else make_engine(name))
        assert ev.ok, ev.reason
        assert_sane(ev)
