"""Exact gradients of the linear gains against central finite differences of the linear engine.

Finite differences relax every perturbed material from the lattice start (Newton to round-off,
as the engine does). Step 1e-4 in k, omega and phase: the truncation error (h^2 G''') is ~1e-8 of
the largest derivative and the relaxation's round-off (~1e-14 in positions) contributes ~1e-10;
the tolerance is 1e-6 of the largest derivative of the same gain.
"""
from __future__ import annotations

import time

import numpy as np
import pytest

from granwork.linear import packing as L
from granwork.evaluation import engine_gains
from granwork.linear import gradient as LG
from granwork.system.geometry import Lattice
from granwork.linear.engine import LinearEngine
from granwork.system.material import from_dict
from granwork.system.model import Model

OMEGAS = np.array([10.0, 20.0])
PHASE = 0.3
H = 1e-4
RTOL = 1e-6


def _setup(rows, cols):
    lat = Lattice(rows, cols)
    return lat, (lat.diameter, lat.lx, lat.ly, lat.default_source, 1, 2 * cols + 2, lat.default_output)


def _gains(lat, args, k, mixing, contact, omegas=OMEGAS, phase=PHASE):
    pos = L.relax(lat.positions(), k, lat.diameter, lat.lx, lat.ly, mixing, contact)
    return L.linear_gains(pos, k, *args, omegas, 1e-3, phase, 1.0, 1.0, mixing, contact)


def _jacobian(lat, args, k, mixing, contact):
    pos = L.relax(lat.positions(), k, lat.diameter, lat.lx, lat.ly, mixing, contact)
    return LG.gains_and_jacobian(pos, k, *args, OMEGAS, 1e-3, PHASE, 1.0, 1.0, mixing, contact,
                                 wrt_omega=True, wrt_phase=True)


def _assert_close(fd, exact, scale):
    """``fd``, ``exact`` [n_omega, 4, ...]; ``scale`` [n_omega, 4]: the largest |dG| of that gain."""
    err = np.abs(fd - exact).reshape(*scale.shape, -1).max(axis=-1)
    assert np.all(err <= RTOL * scale), f"worst relative error {np.max(err / scale):.3g}"


@pytest.mark.parametrize("contact", L.CONTACTS)
@pytest.mark.parametrize("mixing", L.MIXINGS)
@pytest.mark.parametrize("shape", [(5, 6), (10, 10)])
def test_jacobian_matches_finite_differences(shape, mixing, contact):
    lat, args = _setup(*shape)
    # continuous stiffnesses: no two disks equal, so both mixings are differentiable everywhere
    k = np.random.default_rng(sum(shape) + len(mixing) + len(contact)).uniform(1, 10, lat.n)
    g, jac = _jacobian(lat, args, k, mixing, contact)
    assert jac.shape == (2, 4, lat.n + 2)
    np.testing.assert_allclose(g, _gains(lat, args, k, mixing, contact), rtol=0, atol=1e-13)
    scale = np.abs(jac).max(axis=-1)
    # every disk of 5x6; on 10x10 (0.15 s per evaluation on this machine) 12 disks drawn at random
    # plus two random directions, which check all 100 entries at once
    rng = np.random.default_rng(11)
    dirs = list(np.eye(lat.n)) if lat.n <= 30 else \
        list(np.eye(lat.n)[rng.choice(lat.n, 12, replace=False)]) + list(rng.normal(size=(2, lat.n)) / np.sqrt(lat.n))
    for v in dirs:
        fd = (_gains(lat, args, k + H * v, mixing, contact) - _gains(lat, args, k - H * v, mixing, contact)) / (2 * H)
        _assert_close(fd, jac[:, :, :lat.n] @ v, scale)
    fd_w = np.stack([(_gains(lat, args, k, mixing, contact, [w + H]) - _gains(lat, args, k, mixing, contact, [w - H]))[0]
                     for w in OMEGAS]) / (2 * H)
    _assert_close(fd_w, jac[:, :, lat.n], scale)
    fd_p = (_gains(lat, args, k, mixing, contact, phase=PHASE + H)
            - _gains(lat, args, k, mixing, contact, phase=PHASE - H)) / (2 * H)
    _assert_close(fd_p, jac[:, :, lat.n + 1], scale)


def _equal_clusters(lat, k, mixing, contact):
    """Groups of disks joined by contacts between equal stiffnesses (connected components)."""
    pos = L.relax(lat.positions(), k, lat.diameter, lat.lx, lat.ly, mixing, contact)
    i, j, *_ = L.contacts(pos, lat.diameter, lat.lx, lat.ly)
    parent = list(range(lat.n))

    def root(a):
        while parent[a] != a:
            a = parent[a]
        return a
    for a, b in zip(i, j):
        if k[a] == k[b]:
            parent[root(a)] = root(b)
    groups: dict[int, list[int]] = {}
    for a in range(lat.n):
        groups.setdefault(root(a), []).append(a)
    return list(groups.values())


@pytest.mark.parametrize("contact", L.CONTACTS)
@pytest.mark.parametrize("shape", [(5, 6), (10, 10)])
def test_published_equal_pairs_exact_along_equality_preserving_directions(shape, contact, best_seed1):
    """On the 0.1 grid many neighbours are equal (k_ij = k_i). Moving a whole cluster of equal
    disks together keeps every equality, so there the published gains are smooth and the
    gradient (dk_ij/dk_i = dk_ij/dk_j = 1/2 on equal pairs) must match finite differences."""
    lat, args = _setup(*shape)
    if shape == (5, 6):
        k = np.array(best_seed1["stiffness"])
    else:
        k = np.round(np.random.default_rng(7).uniform(1, 10, lat.n), 0)  # coarse grid: large clusters
    clusters = _equal_clusters(lat, k, "published", contact)
    assert max(len(c) for c in clusters) >= 2  # the test must exercise the equal branch
    g, jac = _jacobian(lat, args, k, "published", contact)
    scale = np.abs(jac).max(axis=-1)
    # every cluster of equal disks, and a few single disks (their partials are tested above)
    clusters = [c for c in clusters if len(c) > 1] + [c for c in clusters if len(c) == 1][:3]
    for c in clusters:
        v = np.zeros(lat.n)
        v[c] = 1.0 / np.sqrt(len(c))  # a unit step: the truncation error grows with |v|^2
        fd = (_gains(lat, args, k + H * v, "published", contact)
              - _gains(lat, args, k - H * v, "published", contact)) / (2 * H)
        _assert_close(fd, jac[:, :, :lat.n] @ v, scale)
    # across an equality the published law jumps (k_ij: k -> ~k/2): separating one disk of a
    # pair moves the gains by far more than any gradient predicts, which is why the docstring
    # calls the gradient valid along equality-preserving directions only
    big = max(clusters, key=len)
    e = np.zeros(lat.n)
    e[big[0]] = H
    jump = np.abs(_gains(lat, args, k + e, "published", contact) - g).max()
    assert jump > 1e3 * H * np.abs(jac[:, :, big[0]]).max()


def test_pair_stiffness_partials():
    ki = np.array([2.0, 3.0, 7.5, 4.0])
    kj = np.array([5.0, 3.1, 1.0, 4.0])
    for mixing in L.MIXINGS:
        di, dj = LG.pair_stiffness_partials(ki, kj, mixing)
        off = ki != kj
        h = 1e-6
        fd_i = (L.pair_stiffness(ki + h, kj, "series") - L.pair_stiffness(ki - h, kj, "series")) / (2 * h)
        fd_j = (L.pair_stiffness(ki, kj + h, "series") - L.pair_stiffness(ki, kj - h, "series")) / (2 * h)
        np.testing.assert_allclose(di[off], fd_i[off], rtol=1e-8)
        np.testing.assert_allclose(dj[off], fd_j[off], rtol=1e-8)
    di, dj = LG.pair_stiffness_partials(ki, kj, "published")
    assert di[3] == dj[3] == 0.5  # the equal branch k_ij = k_i: slope 1 along (1, 1), split evenly
    di, dj = LG.pair_stiffness_partials(ki, kj, "series")
    assert di[3] == dj[3] == 0.25


def test_radial_third_matches_finite_differences():
    r = np.linspace(0.095, 0.1054, 7)
    k = np.linspace(1, 10, 7)
    for contact in L.CONTACTS:
        h = 1e-7
        fd = (L._radial(r + h, 0.10553, k, contact)[2] - L._radial(r - h, 0.10553, k, contact)[2]) / (2 * h)
        np.testing.assert_allclose(LG.radial_third(r, 0.10553, k, contact), fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())


def test_material_wrapper_matches_engine(best_seed1):
    m = from_dict(best_seed1)
    model = Model()
    eng = LinearEngine()
    g, jac = LG.material_gains_and_jacobian(m, model, [10.0, 20.0], engine=eng)
    maps, _ = engine_gains(eng, m, model, [10.0, 20.0])
    np.testing.assert_array_equal(g, np.stack([maps[10.0][:, 0], maps[20.0][:, 0]]))
    assert jac.shape == (2, 4, 30)


@pytest.mark.parametrize("shape", [(5, 6), (10, 10), (20, 20)])
def test_gradient_cost(shape, monkeypatch):
    """The Jacobian costs n_omega complex factorisations (the forward ones, with the adjoint as
    one more right-hand side) plus one real one for all frequencies, whatever the number of disks; the time against
    one evaluation (relax + gains) is printed (run with -s), not asserted."""
    lat, args = _setup(*shape)
    k = np.random.default_rng(1).uniform(1, 10, lat.n)
    factored = []
    real_solve = LG._solve

    def counting(a, rhs):
        factored.append(a.shape)
        return real_solve(a, rhs)
    monkeypatch.setattr(LG, "_solve", counting)
    def best(f, repeats=5):  # the machine is shared: the fastest of a few runs
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            value = f()
            times.append(time.perf_counter() - t)
        return value, min(times)
    pos, t_relax = best(lambda: L.relax(lat.positions(), k, lat.diameter, lat.lx, lat.ly))
    g0, t_gains = best(lambda: L.linear_gains(pos, k, *args, OMEGAS))
    factored.clear()
    (g, jac), t_jac = best(lambda: LG.gains_and_jacobian(pos, k, *args, OMEGAS), repeats=1)
    np.testing.assert_allclose(g, g0, rtol=0, atol=1e-13)
    assert len(factored) == len(OMEGAS) + 1
    _, t_jac = best(lambda: LG.gains_and_jacobian(pos, k, *args, OMEGAS))
    print(f"\n{shape[0]}x{shape[1]}: relax {t_relax:.4f} s, gains {t_gains:.4f} s, gains+Jacobian {t_jac:.4f} s; "
          f"Jacobian / evaluation = {t_jac / (t_relax + t_gains):.2f}, / gains alone = {t_jac / t_gains:.2f}; "
          f"finite differences would cost {2 * lat.n} evaluations")
