"""One relaxation criterion (``granwork.system.model.relaxation_tolerance``), always checked:
both engines stop at it, and a relaxation that cannot reach it is a failed evaluation with its
reason, not a packing scored as if relaxed."""
from __future__ import annotations

import numpy as np
import pytest

from granwork.evaluation import evaluate, make_engine
from granwork.linear import packing
from granwork.system.material import from_dict
from granwork.system.model import fire_component_tolerance, model_for, relaxation_tolerance


@pytest.fixture(scope="module")
def best(best_seed1):
    return from_dict({k: best_seed1[k] for k in ("stiffness", "input1", "input2")})


def test_the_published_criterion_and_its_lammps_form():
    model = model_for("published")
    assert relaxation_tolerance(model, 30) == 1e-11  # sum |F| < 1e-11 (REFERENCE.md)
    assert fire_component_tolerance(model, 30) * 60 == pytest.approx(1e-11)  # 60 components bound the sum
    assert relaxation_tolerance(model, 100) == pytest.approx(1e-11 * 100 / 30)


def test_linear_relaxation_meets_the_criterion(best):
    lat = best.lattice
    model = model_for("published")
    pos = make_engine("linear").relax(best, model).relaxed
    _, f = packing.energy_and_forces(pos, best.k, lat.diameter, lat.lx, lat.ly)
    assert np.abs(f).sum() < relaxation_tolerance(model, best.n)


@pytest.mark.parametrize("engine", ["linear", "lammps"])
def test_unreachable_criterion_is_a_failed_evaluation_with_its_reason(best, engine):
    model = model_for("published", fire_ftol=1e-40)  # below round-off: no minimiser gets there
    ev = evaluate(best, model, [10.0], engine=make_engine(engine))
    assert ev.status == "failed"
    assert "did not converge" in ev.reason


def test_lbfgs_result_is_checked_too(best):
    lat = best.lattice
    with pytest.raises(packing.RelaxationFailed, match="did not converge"):
        packing.relax(lat.positions(), best.k, lat.diameter, lat.lx, lat.ly, method="lbfgs", tol=1e-40)


@pytest.mark.parametrize("rows, cols", [(5, 6), (10, 10)])
def test_sparse_newton_lands_on_the_dense_minimum(rows, cols):
    """Above the crossover relax() factors with a sparse LU; it must be the same minimum (the
    centre of mass held, as the dense step's rank-one lift holds it) and pass the same criterion."""
    from granwork.system.geometry import Lattice
    lat = Lattice(rows, cols)
    k = np.round(np.random.default_rng(rows).uniform(1, 10, lat.n), 1)
    n, tol = lat.n, 1e-11 * max(1, lat.n / 30)

    def fun(q):
        e, f = packing.energy_and_forces(q.reshape(n, 2), k, lat.diameter, lat.lx, lat.ly)
        return e, -f.ravel()

    q0 = lat.positions().ravel()
    dense = packing._newton(q0.copy(), fun, lambda q: packing.hessian(q.reshape(n, 2), k, lat.diameter, lat.lx,
                                                                      lat.ly), n, tol)
    sparse = packing._newton_sparse(q0.copy(), fun, lambda q: packing.hessian_sparse(
        q.reshape(n, 2), k, lat.diameter, lat.lx, lat.ly), n, tol)
    assert np.max(np.abs(dense - sparse)) < 1e-12
    assert np.abs(fun(sparse)[1]).sum() < tol
    assert abs(np.mean(sparse[0::2] - q0[0::2])) < 1e-15  # no drift along the zero mode
