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


@pytest.mark.lammps
def test_relax_newton_lands_on_one_minimum_wherever_fire_stops(best_seed1):
    """FIRE stops anywhere inside its tolerance (on another rank count, elsewhere); relax_newton
    moves its packing to the exact minimum: two FIRE tolerances 1e5 apart give packings 1e-11
    apart, refined they agree to round-off, with the linear engine's relaxation too."""
    from dataclasses import replace
    from granwork.linear.engine import LinearEngine
    from granwork.md.engine import LammpsEngine
    from granwork.system.material import from_dict
    from granwork.system.model import model_for
    m = from_dict(best_seed1)
    eng = LammpsEngine()
    loose, tight = (replace(model_for(), fire_ftol=f) for f in (1e-6, 1e-11))
    a, b = eng.relax(m, loose), eng.relax(m, tight)
    assert np.max(np.abs(a.relaxed - b.relaxed)) > 1e-11  # the two stopping points differ
    ra, rb = (eng.relax(m, replace(x, relax_newton=True)) for x in (loose, tight))
    assert np.max(np.abs(ra.relaxed - rb.relaxed)) < 1e-13
    exact = LinearEngine().relax(m, tight).relaxed
    assert np.max(np.abs(ra.relaxed - exact)) < 1e-13
    lat = m.lattice  # the packing LAMMPS starts the driven run from: the same move, inside the box
    assert np.all((ra.native[:, 0] >= 0) & (ra.native[:, 0] < lat.lx))
    assert np.max(np.abs(np.mod(ra.native[:, 0] - ra.relaxed[:, 0] + lat.lx / 2, lat.lx) - lat.lx / 2)) < 1e-12
