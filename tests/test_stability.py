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


def assert_finite_gains(ev):
    """A successful evaluation with finite, non-negative gains at every omega."""
    assert ev.ok, ev.reason
    assert ev.gains
    for g in ev.gains.values():
        assert g.shape == (4,) and np.all(np.isfinite(g)) and np.all(g >= 0)


def assert_failed_because(ev, words):
    """A failed evaluation whose one-line reason says ``words``."""
    assert not ev.ok and not ev.gains
    assert words in ev.reason and "\n" not in ev.reason, ev.reason


@pytest.mark.parametrize("k", [[1] * 30, [10] * 30, CHECKER, [1 if i % 2 else 10 for i in range(30)]],
                         ids=["all1", "all10", "checker", "stripes"])
@pytest.mark.parametrize("engine_name", ["lammps", "linear"])
def test_stiffness_extremes(k, engine_name):
    ev = evaluate(material(k), model_for("published", **SHORT), [10.0], make_engine(engine_name))
    assert_finite_gains(ev)


def test_amplitudes_from_linear_to_contacts_opening(engine):
    m = material(CHECKER)
    gains = {}
    for a in (1e-4, 1e-3, 3e-3, 1e-2):
        ev = evaluate(m, model_for("published", amplitude=a, **SHORT), [10.0], engine)
        assert_finite_gains(ev)
        gains[a] = ev.gains[10.0]
    # in the linear regime the gains do not depend on the amplitude (measured: 4e-4 apart)
    np.testing.assert_allclose(gains[1e-4], gains[1e-3], rtol=2e-3)
    # contacts open: the response saturates (measured: G00 0.85 at 1e-3, 0.80 at 3e-3, 0.43 at 1e-2)
    assert np.all(gains[1e-2] < 0.7 * gains[1e-3]) and np.all(gains[3e-3] < gains[1e-3])
    # disks fly apart: a failure with its reason, not a number (the copies stacked in z share the
    # box's walls, so a disk through them leaves the box; stacked in y it reached the gap first)
    ev = evaluate(m, model_for("published", amplitude=3e-2, **SHORT), [10.0], engine)
    assert_failed_because(ev, "disks pushed through the walls")


def test_frequencies_up_to_beyond_the_highest_mode(engine):
    m = material(CHECKER)
    with pytest.raises(InputError, match="whole period"):
        validate(model_for("published", **SHORT), m.lattice, [1.0])  # 2.6 time units recorded
    for w in (1.0, 10.0, 60.0, 150.0, 400.0):
        model = model_for("published", steps=6000 if w < 3 else 2000)
        validate(model, m.lattice, [w])
        ev = evaluate(m, model, [w], engine)
        assert_finite_gains(ev)
    # far above every mode the packing cannot follow
    assert np.all(ev.gains[400.0] < 1e-3)


def test_time_step_up_to_and_past_the_stability_limit(engine):
    lat = Lattice(5, 6)
    limit = stability_limit(lat, "published", "harmonic", 1.0)
    assert 0.02 < limit < 0.03  # D/4: the published D/40 has a factor 10 margin
    m = material([10] * 30)
    assert_finite_gains(evaluate(m, model_for("published", dt=0.5 * limit, steps=2000), [10.0], engine))
    # just below the limit the integrator is still stable (the stiffest material, its fastest
    # mode excited by round-off only) with damping on the current velocity
    for scheme in ("half-step", "second-order"):
        edge = evaluate(m, model_for("published", dt=0.995 * limit, steps=2000, damping_scheme=scheme),
                        [10.0], engine)
        assert_finite_gains(edge)
        assert np.all(edge.gains[10.0] < 10)  # no runaway hidden in a finite number
    with pytest.raises(InputError, match="stability limit"):
        validate(model_for("published", dt=1.01 * limit), lat, [10.0])


def test_the_published_lagged_damping_has_its_own_stability_limit(engine):
    """The published scheme's -B v^{n-1} amplifies earlier than velocity Verlet's 2/omega_max: the
    all-10 packing lost atoms from 0.97 of it while validate accepted the step (bug)."""
    lat = Lattice(5, 6)
    limit = stability_limit(lat, "published", "harmonic", 1.0)
    lagged = stability_limit(lat, "published", "harmonic", 1.0, 1.0, "published")
    assert 0.65 * limit < lagged < 0.75 * limit
    m = material([10] * 30)
    edge = evaluate(m, model_for("published", dt=0.995 * lagged, steps=2000), [10.0], engine)
    assert_finite_gains(edge)
    assert np.all(edge.gains[10.0] < 10)
    past = evaluate(m, model_for("published", dt=0.97 * limit, steps=2000), [10.0], engine)
    assert past.status == "failed"  # what validate must now refuse up front
    with pytest.raises(InputError, match="published lagged damping"):
        validate(model_for("published", dt=0.97 * limit), lat, [10.0])
    validate(model_for("published", dt=0.97 * limit, damping_scheme="half-step"), lat, [10.0])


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
        assert_finite_gains(ev)
