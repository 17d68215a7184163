"""The fast paths of the linear engine against the plain ones: the small-packing kernel
(granwork.linear.dense) bit for bit against packing's functions, the batched relaxation
(granwork.linear.batch) bit for bit against single ones, and the genome-determined start
(granwork.linear.start) landing on the lattice start's minimum."""
from __future__ import annotations

import numpy as np
import pytest

from granwork.evaluation import evaluate
from granwork.linear import batch, dense, packing as L, start
from granwork.linear.engine import LinearEngine
from granwork.system.geometry import Lattice
from granwork.system.material import from_dict
from granwork.system.model import Model, relaxation_tolerance

LAT = Lattice(5, 6)


def _materials(count: int, seed: int, lat: Lattice = LAT):
    """Random materials as bench speed draws them (stiffness on the 0.1 grid of [1, 10])."""
    rng = np.random.default_rng(seed)
    n = lat.n
    allowed = [i for i in range(n) if i not in (lat.default_source, lat.default_output)]
    out = []
    for _ in range(count):
        i1, i2 = rng.choice(allowed, 2, replace=False)
        out.append(from_dict({"stiffness": np.round(rng.uniform(1, 10, n), 1).tolist(), "input1": int(i1),
                              "input2": int(i2), "rows": lat.rows, "cols": lat.cols}))
    return out


def _same(a, b) -> bool:
    return np.asarray(a).tobytes() == np.asarray(b).tobytes()


@pytest.mark.parametrize("contact", L.CONTACTS)
@pytest.mark.parametrize("mixing", L.MIXINGS)
def test_kernel_is_bit_identical_to_packing(contact, mixing):
    rng = np.random.default_rng(0)
    lat = LAT
    for m in _materials(6, 1):
        k = m.k.copy()
        k[[1, 2]] = k[0]  # equal neighbours: the published k_ij = k_i branch
        kernel = dense.Packing(k, lat.diameter, lat.lx, lat.ly, mixing, contact)
        q0 = lat.positions() + rng.normal(scale=2e-3, size=(lat.n, 2))
        q0[::4, 0] += lat.lx  # unwrapped images (minimum image in x)
        # far moves re-anchor the pairs in reach; every point must still agree to the bit
        for shift in (0.0, 0.05 * lat.diameter, 0.3 * lat.diameter):
            pos = q0 + shift * rng.normal(size=q0.shape) * (shift > 0)
            p = kernel.at(pos.ravel().copy())
            e, f = L.energy_and_forces(pos, k, lat.diameter, lat.lx, lat.ly, mixing, contact)
            assert p.energy == e
            assert _same(p.gradient, -f.ravel())
            assert _same(p.hessian(), L.hessian(pos, k, lat.diameter, lat.lx, lat.ly, mixing, contact))
            pairs, walls = p.contacts()
            want = L.contacts(pos, lat.diameter, lat.lx, lat.ly)
            assert all(_same(a, b) for a, b in zip(pairs, want))
            assert all(_same(a, b) for a, b in zip(walls, L._wall_contacts(pos, lat.diameter, lat.ly)))


def test_pairs_out_of_reach_cannot_touch():
    """The drift bound: a pair left out at the reference stays apart while no disk has moved by
    DRIFT in x or y, whatever the pair's direction (the diagonal one is the worst)."""
    d, lx = LAT.diameter, LAT.lx
    gi, gj = np.array([[0], [1]]), np.array([[2], [3]])  # one pair: disks 0 and 1
    drift = dense.DRIFT * d * (1 - 1e-12)
    for angle in np.linspace(0, np.pi, 37):
        u = np.array([np.cos(angle), np.sin(angle)])
        for gap in (1.0, 1.0 + 1e-7, 1.01):  # at the reach, then just beyond it
            ref = np.concatenate([[1.0, 1.0], [1.0, 1.0] + gap * dense.CANDIDATE_REACH * d * u])
            if dense.within_reach(ref, gi, gj, lx, d)[0]:
                continue
            # both disks moved towards each other by the most a component bound allows
            step = drift * np.sign(np.round(u, 12))
            moved = ref + np.concatenate([step, -step])
            assert np.hypot(*(moved[2:] - moved[:2])) >= d
    # and on the lattice most pairs are out of reach: the point of it
    _, _, gi, gj, _ = dense.layout(LAT.n)
    assert (~dense.within_reach(LAT.positions().ravel(), gi, gj, lx, d)).mean() > 0.7


@pytest.mark.parametrize("mixing", L.MIXINGS)
def test_batched_relaxations_equal_single_ones_bit_for_bit(mixing):
    lat = LAT
    model = Model()
    mats = _materials(24, 3)
    tol = relaxation_tolerance(model, lat.n)
    starts = np.array([start.predicted(lat, m.k) for m in mats])
    ks = np.array([m.k for m in mats])
    together = batch.relax_many(starts, ks, lat.diameter, lat.lx, lat.ly, mixing, tol)
    # batch composition must not matter either: the odd ones again, alone
    odd = batch.relax_many(starts[1::2], ks[1::2], lat.diameter, lat.lx, lat.ly, mixing, tol)
    for a, m in enumerate(mats):
        alone, point = L.relax_state(starts[a], m.k, lat.diameter, lat.lx, lat.ly, mixing, method="newton", tol=tol)
        pos, there = together[a]
        assert pos is not None and _same(pos, alone)
        # the batch's point at the result: the drive's Hessian and contacts, as the kernel's
        assert _same(there.hessian(), point.hessian())
        assert all(_same(x, y) for x, y in zip(sum(there.contacts(), ()), sum(point.contacts(), ())))
        if a % 2:
            assert _same(odd[a // 2][0], alone)


def test_prefetch_gives_the_evaluations_of_a_plain_engine():
    model = Model()
    mats = _materials(12, 4) + _materials(2, 5, Lattice(10, 10))  # 10 x 10: not batched, still evaluated
    fetched = LinearEngine()
    assert fetched.prefetch(mats, model) == 12
    plain = LinearEngine()
    for m in mats:
        a, b = evaluate(m, model, [10.0, 20.0], fetched), evaluate(m, model, [10.0, 20.0], plain)
        assert a.ok and b.ok
        assert _same(a.relaxed, b.relaxed)
        assert all(_same(a.gains[w], b.gains[w]) for w in (10.0, 20.0))


def test_a_port_mutation_reuses_its_parents_point(monkeypatch):
    # the parent, then others, then the parent's stiffnesses with moved inputs: the child's drive
    # takes the kept Hessian and contacts (no kernel evaluation), with the gains of a fresh engine
    model = Model()
    parent, *others = _materials(4, 6)
    free = [i for i in range(LAT.n) if i not in (LAT.default_source, LAT.default_output, parent.input1, parent.input2)]
    child = from_dict(parent.to_dict() | {"input1": free[0], "input2": free[-1]})
    engine = LinearEngine()
    for m in (parent, *others):
        evaluate(m, model, [10.0], engine)
    calls = []
    real = dense.Packing.at
    monkeypatch.setattr(dense.Packing, "at", lambda self, q: calls.append(1) or real(self, q))
    ev = evaluate(child, model, [10.0], engine)
    assert calls == []
    monkeypatch.undo()
    fresh = evaluate(child, model, [10.0], LinearEngine())
    assert _same(ev.gains[10.0], fresh.gains[10.0]) and ev.error_estimate == fresh.error_estimate


def test_predicted_start_lands_on_the_lattice_start_minimum():
    """The start moves the result only in the round-off: gains within 1e-12 of the lattice start's."""
    lat = LAT
    model = Model()
    tol = relaxation_tolerance(model, lat.n)
    worst = 0.0
    for m in _materials(20, 6):
        args = (m.k, lat.diameter, lat.lx, lat.ly, model.mixing, model.contact)
        from_start = L.relax(start.predicted(lat, m.k), *args, method="newton", tol=tol)
        from_lattice = L.relax(lat.positions(), *args, tol=tol)
        g = [L.linear_gains(p, m.k, lat.diameter, lat.lx, lat.ly, m.source_index, m.input1, m.input2,
                            m.output_index, [10.0, 20.0]) for p in (from_start, from_lattice)]
        worst = max(worst, float(np.max(np.abs(g[0] / g[1] - 1))))
        assert np.abs(from_start - from_lattice).max() < 1e-12
    assert worst < 1e-12


def test_predicted_start_is_a_function_of_the_genome():
    lat = LAT
    k = _materials(1, 7)[0].k
    first = start.predicted(lat, k)
    start.table.cache_clear()  # a new process builds the table again: the same bits
    assert _same(start.predicted(lat, k), first)
    # the minimum depends on the ratios only, and so does the start (to the round-off of log)
    assert np.abs(start.predicted(lat, 3.0 * k) - first).max() < 1e-14
    # a start closer than the lattice: fewer Newton iterations on average
    assert np.abs(first - L.relax(lat.positions(), k, lat.diameter, lat.lx, lat.ly)).max() < \
        np.abs(lat.positions() - L.relax(lat.positions(), k, lat.diameter, lat.lx, lat.ly)).max()


def test_evaluate_batch_with_prefetch_equals_one_by_one(tmp_path, capsys):
    """granwork evaluate --batch relaxes a linear batch together first: the gains are bit for bit
    those of each material evaluated alone by a fresh engine."""
    import json
    from granwork import cli
    from granwork.bench.speed import random_materials
    from granwork.evaluation import evaluate
    from granwork.linear.engine import LinearEngine
    from granwork.system.model import model_for
    mats = random_materials(6, np.random.default_rng(3))
    path = tmp_path / "batch.json"
    path.write_text(json.dumps({"materials": [m.to_dict() | {"rows": 5, "cols": 6} for m in mats]}))
    assert cli.main(["evaluate", "--batch", str(path), "--engine", "linear", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(rows) == 6
    for m, row in zip(mats, rows):
        alone = evaluate(m, model_for(), [10.0], LinearEngine()).gains[10.0]
        assert [row["gains"][c] for c in ("00", "01", "10", "11")] == [float(v) for v in alone]


def test_stack_hessian_of_kept_dofs_is_the_full_hessians_rows_and_columns():
    # batch._Stack.at(keep=...): harmonic balance's free-free tangent assembled directly, the
    # same terms as the full Hessian's entries summed in another order (equal to round-off,
    # each row's bits independent of the rows beside it), the ports' rows and columns left out
    from granwork.linear import batch
    from granwork.linear.engine import LinearEngine
    from granwork.system.material import from_dict
    from granwork.system.model import model_for
    rng = np.random.default_rng(1)
    m = from_dict({"stiffness": np.round(rng.uniform(1, 10, 30), 1).tolist(), "input1": 8, "input2": 20})
    model = model_for("accurate")
    pos = LinearEngine().relax(m, model).relaxed.ravel()
    q = pos + 1e-2 * rng.standard_normal((64, 60))
    st = batch._Stack(np.tile(m.k, (64, 1)), m.lattice.diameter, m.lattice.lx, m.lattice.ly, model.mixing)
    keep = np.setdiff1d(np.arange(60), [0, 1, 16, 17, 40, 41])
    _, g, h, _ = st.at(np.arange(64), q, lift=False)
    _, g2, h2, _ = st.at(np.arange(64), q, lift=False, keep=keep)
    want = h[:, keep[:, None], keep[None, :]]
    assert np.abs(h2 - want).max() <= 1e-13 * np.abs(want).max() and np.array_equal(g, g2)
    assert np.any(h2 != 0)
    _, _, h4, _ = st.at(np.arange(5, 8), q[5:8], lift=False, keep=keep)
    assert np.array_equal(h4, h2[5:8])
    # hessian=False: the same gradients, no Hessian (the residual where no Newton step follows)
    _, g3, h3, _ = st.at(np.arange(64), q, lift=False, keep=keep, hessian=False)
    assert h3 is None and np.array_equal(g, g3)


def test_prefetch_with_omegas_drives_each_material_bit_for_bit_as_alone(monkeypatch):
    """prefetch(..., omegas) solves the batch's four cases together (granwork.linear.drive_batch):
    every evaluation is bit for bit a plain engine's, gains, error estimate and opening ratios;
    a child of a kept parent (port mutation), a material with its own phase, a lattice the batch
    does not take and a material then driven at other frequencies included."""
    model = Model()
    mats = _materials(10, 8)
    parent = mats[0]
    free = [i for i in range(LAT.n) if i not in (LAT.default_source, LAT.default_output, parent.input1, parent.input2)]
    child = from_dict(parent.to_dict() | {"input1": free[0], "input2": free[-1]})
    phased = from_dict(mats[1].to_dict() | {"phase": 0.7})
    big = _materials(1, 9, Lattice(10, 10))[0]
    engine = LinearEngine()
    evaluate(parent, model, [10.0, 20.0], engine)  # kept: the child's relaxation is a cache hit
    batch_mats = mats[1:] + [child, phased, big]
    engine.prefetch(batch_mats, model, [20.0, 10.0])
    singles = []
    real = L.steady_state_cases
    monkeypatch.setattr(L, "steady_state_cases", lambda *a, **k: singles.append(1) or real(*a, **k))
    for m, ws in [(m, [10.0, 20.0]) for m in batch_mats] + [(mats[2], [30.0])]:  # mats[2] again, elsewhere
        before = len(singles)
        a = evaluate(m, model, ws, engine)
        alone = len(singles) > before
        b = evaluate(m, model, ws, LinearEngine())
        assert a.ok and b.ok
        assert alone == (m is big or ws == [30.0])  # solved by the prefetch, but for those two
        assert _same(a.relaxed, b.relaxed)
        assert all(_same(a.gains[w], b.gains[w]) for w in ws) and a.error_estimate == b.error_estimate
    # the drives themselves: every phasor and opening amplitude of the batch as packing's
    from granwork.linear import drive_batch
    points = [engine._points.get(engine._key(m, model)) for m in mats[1:6]]
    hs = [p.hessian() for p in points]
    ports = [(m.source_index, m.input1, m.input2) for m in mats[1:6]]
    phases = [0.0, 0.3, 1.0, 2.5, 0.0]
    u = drive_batch.steady_state_cases_many(hs, 1.0, 1.0, [10.0, 20.0], ports, 1e-3, phases)
    first, ok = drive_batch.opening_amplitude_many(u, 1e-3, LAT.diameter, points)
    assert ok.all()
    for k, (p, m) in enumerate(zip(points, mats[1:6])):
        # the single drive's opening terms, read off the point, are packing's from its contacts
        assert all(_same(x, y) for x, y in zip(p.opening_terms(LAT.diameter),
                                                 L.opening_terms(LAT.diameter, *p.contacts())))
        alone = real(hs[k], 1.0, 1.0, [10.0, 20.0], *ports[k], 1e-3, phases[k])
        assert _same(u[k], alone)
        assert _same(first[k], L.opening_amplitude(p.q.reshape(-1, 2), LAT.diameter, LAT.lx, LAT.ly, alone, 1e-3))


def test_batch_energies_are_the_plain_sums():
    # batch._energies sums runs of one compress: the numbers of the per-row expression it
    # replaces (dense.Packing.at's), bit for bit, for runs of every length a 5 x 6 packing has
    rng = np.random.default_rng(10)
    n = LAT.n
    b, p = 40, 140
    e, on = rng.uniform(0, 1, (b, p)), rng.uniform(size=(b, p)) < rng.uniform(0, 1, (b, 1))
    ew, bot, top = rng.uniform(0, 1, (b, n)), rng.uniform(size=(b, n)) < 0.3, rng.uniform(size=(b, n)) < 0.3
    want = [float(e[a][on[a]].sum() + np.concatenate([ew[a][bot[a]], ew[a][top[a]]]).sum()) for a in range(b)]
    assert _same(batch._energies(e, on, ew, bot, top), np.array(want))


def test_kernel_and_packing_with_no_pair_in_reach():
    # a line-search trial can fling the disks apart (seen in a polish descent): no pair is then in
    # reach, np.bincount of nothing is int64, and the forces' wall term raised a casting error
    lat = LAT
    k = np.linspace(1.0, 10.0, lat.n)
    pos = lat.positions().copy()
    pos[:, 1] = 1e3 * lat.diameter * np.arange(lat.n)  # far apart vertically, one below the wall
    kernel = dense.Packing(k, lat.diameter, lat.lx, lat.ly)
    p = kernel.at(pos.ravel().copy())
    e, f = L.energy_and_forces(pos, k, lat.diameter, lat.lx, lat.ly)
    assert p.gradient.dtype == f.dtype == np.float64
    assert p.energy == e and _same(p.gradient, -f.ravel())
