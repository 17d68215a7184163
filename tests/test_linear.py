"""Tests of the linear (frequency-domain) engine against finite differences and a short MD."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from granwork.linear import packing as L
from granwork.system.geometry import Lattice

from conftest import DATA

REF = DATA / "relaxed_positions.json"
# inputs of the three materials of relaxed_positions.json, from reference_gains.json
INPUTS = [(29, 2), (0, 16), (10, 23)]
LAT = Lattice(5, 6)
SRC, OUT = LAT.default_source, LAT.default_output


@pytest.fixture(scope="module")
def ref():
    data = json.loads(REF.read_text())
    mats = [(np.array(m["stiffness"]), np.column_stack([m["x"], m["y"]])) for m in data["materials"]]
    return data["diameter"], data["box"][0], data["box"][1], mats


def _fd_hessian(pos, k, d, lx, ly, mixing, contact, h=1e-7):
    """Central differences of the forces, [2n, 2n]."""
    n = len(pos)
    q0 = pos.ravel()
    out = np.empty((2 * n, 2 * n))
    for a in range(2 * n):
        dq = np.zeros(2 * n)
        dq[a] = h
        fp = L.energy_and_forces((q0 + dq).reshape(n, 2), k, d, lx, ly, mixing, contact)[1].ravel()
        fm = L.energy_and_forces((q0 - dq).reshape(n, 2), k, d, lx, ly, mixing, contact)[1].ravel()
        out[:, a] = -(fp - fm) / (2 * h)
    return out


def _test_config(ref, rng):
    """A relaxed reference packing, jiggled off equilibrium, some x shifted by +-Lx."""
    d, lx, ly, mats = ref
    k, pos = mats[0]
    k = k.copy()
    k[[1, 2]] = k[0]  # equal neighbours exercise the published k_ij = k_i branch
    pos = pos + rng.normal(scale=2e-4, size=pos.shape)
    pos[::4, 0] += lx  # unwrapped images must not matter (minimum image in x)
    pos[1::5, 0] -= lx
    return pos, k, d, lx, ly


@pytest.mark.parametrize("contact", L.CONTACTS)
@pytest.mark.parametrize("mixing", L.MIXINGS)
def test_hessian_matches_finite_differences(ref, mixing, contact):
    pos, k, d, lx, ly = _test_config(ref, np.random.default_rng(3))
    i, j, dx, _, _ = L.contacts(pos, d, lx, ly)
    assert np.any(np.abs(pos[j, 0] - pos[i, 0]) > lx / 2), "no contact across the periodic seam"
    assert np.sum(pos[:, 1] < d / 2) + np.sum(ly - pos[:, 1] < d / 2) > 0, "no wall contact"
    H = L.hessian(pos, k, d, lx, ly, mixing, contact)
    fd = _fd_hessian(pos, k, d, lx, ly, mixing, contact)
    assert np.abs(H - fd).max() < 1e-6 * np.abs(H).max()
    np.testing.assert_array_equal(H, H.T)  # assembled symmetric exactly, not just to round-off
    Hs = L.hessian_sparse(pos, k, d, lx, ly, mixing, contact)
    np.testing.assert_allclose(Hs.toarray(), H, rtol=0, atol=1e-12 * np.abs(H).max())


@pytest.mark.parametrize("contact", L.CONTACTS)
def test_forces_are_minus_energy_gradient(ref, contact):
    pos, k, d, lx, ly = _test_config(ref, np.random.default_rng(4))
    n, h = len(pos), 1e-7
    f = L.energy_and_forces(pos, k, d, lx, ly, "series", contact)[1].ravel()
    q0 = pos.ravel()
    g = np.empty(2 * n)
    for a in range(2 * n):
        dq = np.zeros(2 * n)
        dq[a] = h
        g[a] = (L.energy_and_forces((q0 + dq).reshape(n, 2), k, d, lx, ly, "series", contact)[0]
                - L.energy_and_forces((q0 - dq).reshape(n, 2), k, d, lx, ly, "series", contact)[0]) / (2 * h)
    assert np.abs(f + g).max() < 1e-6 * np.abs(f).max()


def test_lj_matches_harmonic_curvature_at_touching():
    r = np.array([0.1 * (1 - 1e-9)])
    for k in (1.0, 7.5):
        e_h, de_h, d2_h = L._radial(r, 0.1, k, "harmonic")
        e_l, de_l, d2_l = L._radial(r, 0.1, k, "lj")
        np.testing.assert_allclose(d2_l, d2_h, rtol=1e-6)
        assert abs(e_l[0]) < 1e-12 and abs(de_l[0]) < 1e-6  # shifted to 0, force 0 at cut


def test_kdtree_contacts_equal_all_pairs(ref, monkeypatch):
    pos, k, d, lx, ly = _test_config(ref, np.random.default_rng(5))
    brute = L.contacts(pos, d, lx, ly)
    monkeypatch.setattr(L, "_ALL_PAIRS_MAX_N", 0)
    tree = L.contacts(pos, d, lx, ly)
    key = lambda c: sorted(zip(c[0].tolist(), c[1].tolist()))  # noqa: E731
    assert key(brute) == key(tree)


def test_relax_reproduces_published_fire(ref):
    d, lx, ly, mats = ref
    for k, pos_ref in mats:
        for method in ("newton", "lbfgs"):
            pos = L.relax(LAT.positions(), k, d, lx, ly, method=method)
            assert np.abs(pos - pos_ref).max() < 1e-12
            assert np.abs(L.energy_and_forces(pos, k, d, lx, ly)[1]).sum() < 1e-11


def test_steady_state_solves_the_equation(ref):
    d, lx, ly, mats = ref
    k, pos = mats[1]
    H = L.hessian(pos, k, d, lx, ly)
    mass = np.linspace(0.5, 2.0, len(k))
    ports = [SRC, 0, 16]
    up = np.array([1e-3, 2e-3j, -5e-4])
    omega, b = 13.0, 0.7
    u = L.steady_state(H, mass, b, omega, ports, up)
    free = np.ones(2 * len(k), bool)
    free[np.ravel([[2 * p, 2 * p + 1] for p in ports])] = False
    m2 = np.repeat(mass, 2)
    resid = (H @ u - omega**2 * m2 * u + 1j * omega * b * u)[free]
    assert np.abs(resid).max() < 1e-10 * np.abs(H @ u).max()
    np.testing.assert_allclose(u[2 * np.array(ports)], up)
    np.testing.assert_array_equal(u[2 * np.array(ports) + 1], 0)


def _dense_gains(H, i1, i2, omega, mass=1.0, b=1.0, amp=1e-3):
    """The four gains at OUT by one dense complex solve per case, written here from the equation
    of motion m x'' = -H x - b x' with the ports' x prescribed (A sin(omega t) when on) and their
    y held: x = Im(u e^{i omega t}) gives (H_ff - omega^2 m + i omega b) u_f = -H_fp u_p."""
    n2 = H.shape[0]
    ports = [SRC, i1, i2]
    fixed = sorted(2 * p + a for p in ports for a in (0, 1))
    free = [q for q in range(n2) if q not in fixed]
    a = H[np.ix_(free, free)] + (1j * omega * b - omega**2 * mass) * np.eye(len(free))
    out = []
    for bits in ((0, 0), (0, 1), (1, 0), (1, 1)):
        up = np.zeros(n2, complex)
        up[2 * SRC], up[2 * i1], up[2 * i2] = amp, amp * bits[0], amp * bits[1]
        uf = np.linalg.solve(a, -H[free] @ up)
        out.append(abs(uf[free.index(2 * OUT)]) / (amp * (1 + sum(bits))))
    return np.array(out)


def test_cases_superpose_and_maps_match_gains(ref):
    d, lx, ly, mats = ref
    k, pos = mats[0]
    i1, i2 = INPUTS[0]
    H = L.hessian(pos, k, d, lx, ly)
    u = L.steady_state_cases(H, 1.0, 1.0, [10.0, 20.0], SRC, i1, i2, 1e-3)
    assert u.shape == (2, 4, len(k), 2)
    np.testing.assert_allclose(u[:, 3], u[:, 1] + u[:, 2] - u[:, 0], atol=1e-15)
    maps = L.linear_gain_maps(pos, k, d, lx, ly, SRC, i1, i2, 10.0)
    gains = L.linear_gains(pos, k, d, lx, ly, SRC, i1, i2, OUT, 10.0)
    assert maps.shape == (4, len(k)) and gains.shape == (4,)
    np.testing.assert_array_equal(maps[:, OUT], gains)
    np.testing.assert_allclose(gains, _dense_gains(H, i1, i2, 10.0), rtol=1e-12)
    np.testing.assert_allclose(maps[:, SRC], 1 / np.array([1, 2, 2, 3]))  # a port shows its drive
    both = L.linear_gains(pos, k, d, lx, ly, SRC, i1, i2, OUT, [10.0, 20.0])
    np.testing.assert_array_equal(both[0], gains)
    # the phase of input 2 only matters when input 2 is on
    ph = L.linear_gains(pos, k, d, lx, ly, SRC, i1, i2, OUT, 10.0, phase=math.pi / 2)
    np.testing.assert_allclose(ph[[0, 2]], gains[[0, 2]], rtol=1e-14)
    assert abs(ph[3] - gains[3]) > 1e-3


def test_sparse_path_equals_dense(ref, monkeypatch):
    d, lx, ly, mats = ref
    k, pos = mats[2]
    dense = L.linear_gain_maps(pos, k, d, lx, ly, SRC, *INPUTS[2], [10.0, 20.0])
    monkeypatch.setattr(L, "_DENSE_MAX_DOF", 0)
    sparse = L.linear_gain_maps(pos, k, d, lx, ly, SRC, *INPUTS[2], [10.0, 20.0])
    np.testing.assert_allclose(sparse, dense, rtol=1e-10)


@pytest.mark.parametrize("kval", [1.0, 10.0])
@pytest.mark.parametrize("mixing", L.MIXINGS)
def test_uniform_stiffness_is_finite(kval, mixing):
    k = np.full(LAT.n, kval)
    d, lx, ly = LAT.diameter, LAT.lx, LAT.ly
    pos = L.relax(LAT.positions(), k, d, lx, ly, mixing)
    g = L.linear_gains(pos, k, d, lx, ly, SRC, 0, 16, OUT, [10.0, 20.0], mixing=mixing)
    assert np.all(np.isfinite(g)) and np.all(g > 0)
    w = L.normal_modes(L.hessian(pos, k, d, lx, ly, mixing), 1.0)
    assert np.all(np.isfinite(w))


def test_normal_modes_and_stability_limit(ref):
    d, lx, ly, mats = ref
    k, pos = mats[0]
    H = L.hessian(pos, k, d, lx, ly)
    w = L.normal_modes(H, 1.0)
    assert np.all(np.diff(w) >= 0)
    assert np.sum(np.abs(w) < 1e-4) == 1 and w[0] > -1e-4  # only the x translation is soft
    free = np.ones(LAT.n, bool)
    free[[SRC, *INPUTS[0]]] = False
    wf = L.normal_modes(H, 1.0, free)
    assert len(wf) == 2 * (LAT.n - 3) and wf[0] > 1.0  # pinned ports remove the zero mode
    np.testing.assert_allclose(L.normal_modes(H, 4.0, free), wf / 2)
    dt = L.max_stable_dt(H, 1.0)
    assert dt <= L.max_stable_dt(H, 1.0, free)
    assert 5 * d / 40 < dt < d  # the published dt = D/40 is stable with a wide margin


# ---- truth: a short, converged MD ------------------------------------------------------------
def _md_gains(k, pos, d, lx, ly, omegas, src, in1, in2, out, amp, dt_ratio=160, t_end=20.0,
              t_discard=10.0, b=1.0):
    """Batch velocity Verlet of the 4 cases x omegas; harmonic contacts, published mixing.

    Written independently of granwork.linear.packing (own forces, all pairs). Damping -b v uses
    v ~ v^{n-1/2} + dt/2 a^{n-1} (second order), and the amplitude at omega is a least-squares
    fit of [1, cos, sin] over the last whole number of periods after t_discard, so neither the
    published first-order damping nor FFT leakage enters. At dt = D/160 and 10 time units of
    transient (e^{-5} decay of every mode, B/2m = 0.5) the gains agree with a D/640, 40-unit
    run (scratch md_ref.py) to ~0.1%.
    """
    n = len(k)
    cases = [(0, 0), (0, 1), (1, 0), (1, 1)]
    sys = [(w, c) for w in omegas for c in cases]
    s = len(sys)
    dt = d / dt_ratio
    nsteps = int(round(t_end / dt))
    w = np.array([x[0] for x in sys])[:, None]
    amps = np.zeros((s, n))
    for a, (_, (b1, b2)) in enumerate(sys):
        amps[a, [src, in1, in2]] = [amp, amp * b1, amp * b2]
    driven = np.zeros(n, bool)
    driven[[src, in1, in2]] = True
    iu, ju = np.triu_indices(n, 1)
    kij = k[iu] * k[ju] / (k[iu] + k[ju])
    kij = np.where(k[iu] == k[ju], k[iu], kij)
    x0, y0 = pos[:, 0], pos[:, 1]
    x = np.tile(x0, (s, 1))
    y = np.tile(y0, (s, 1))
    vx, vy, ax, ay = (np.zeros((s, n)) for _ in range(4))
    off = (np.arange(s) * n)[:, None]
    bi, bj = (iu + off).ravel(), (ju + off).ravel()

    def forces(x, y):
        dx = x[:, ju] - x[:, iu]
        dx -= np.round(dx / lx) * lx
        dy = y[:, ju] - y[:, iu]
        r = np.sqrt(dx * dx + dy * dy)
        f = np.where(r < d, kij * (1 - r / d) / (d * r), 0.0)
        fx = (np.bincount(bj, (f * dx).ravel(), s * n) - np.bincount(bi, (f * dx).ravel(), s * n))
        fy = (np.bincount(bj, (f * dy).ravel(), s * n) - np.bincount(bi, (f * dy).ravel(), s * n))
        fy = fy.reshape(s, n) + np.where(y < d / 2, k * (1 - 2 * y / d) * 2 / d, 0.0)
        fy -= np.where(ly - y < d / 2, k * (1 - 2 * (ly - y) / d) * 2 / d, 0.0)
        return fx.reshape(s, n), fy

    periods = np.floor((t_end - t_discard) * w[:, 0] / (2 * np.pi))
    start = np.round(nsteps - periods * 2 * np.pi / w[:, 0] / dt).astype(int)
    gram = np.zeros((s, 3, 3))
    proj = np.zeros((s, 3, n))
    for step in range(nsteps):
        t = step * dt
        if step:
            x += vx * dt + ax * (dt * dt / 2)
            y += vy * dt + ay * (dt * dt / 2)
            vx += ax * (dt / 2)
            vy += ay * (dt / 2)
        sn = np.sin(w * t)
        x[:, driven] = (x0 + amps * sn)[:, driven]
        y[:, driven] = y0[driven]
        fx, fy = forces(x, y)
        ax, ay = fx - b * (vx + ax * (dt / 2)), fy - b * (vy + ay * (dt / 2))
        ax[:, driven] = 0.0
        ay[:, driven] = 0.0
        if step:
            vx += ax * (dt / 2)
            vy += ay * (dt / 2)
        on = step >= start
        if on.any():
            basis = np.concatenate([np.ones_like(sn), np.cos(w * t), sn], 1) * on[:, None]
            gram += basis[:, :, None] * basis[:, None, :]
            proj += basis[:, :, None] * x[:, None, :]
    c = np.linalg.solve(gram, proj)  # [s, 3, n]: x = c0 + c1 cos + c2 sin
    denom = np.array([amp * (1 + b1 + b2) for _, (b1, b2) in sys])[:, None]
    maps = np.hypot(c[:, 1], c[:, 2]) / denom
    return maps.reshape(len(omegas), 4, n)


def test_linear_gains_agree_with_converged_md(ref):
    d, lx, ly, mats = ref
    k, pos = mats[0]
    i1, i2 = INPUTS[0]
    omegas = [10.0, 20.0]
    md = _md_gains(k, pos, d, lx, ly, omegas, SRC, i1, i2, OUT, 1e-3)
    lin = L.linear_gain_maps(pos, k, d, lx, ly, SRC, i1, i2, omegas)
    # 0.5%: at A = 1e-3 the contacts' geometric nonlinearity alone moves these gains by up to
    # 0.11% (D/640 MD, scratch run_truth.py), the short MD adds ~0.1%
    np.testing.assert_allclose(md[..., OUT], lin[..., OUT], rtol=5e-3)
    assert np.abs(md - lin).max() < 1e-2 * lin.max()


def test_opening_amplitude(ref):
    d, lx, ly, mats = ref
    k, pos = mats[1]
    H = L.hessian(pos, k, d, lx, ly)
    u = L.steady_state_cases(H, 1.0, 1.0, [10.0, 20.0], SRC, *INPUTS[1], 1e-3)
    a = L.opening_amplitude(pos, d, lx, ly, u, 1e-3)
    assert a.shape == (2, 4)
    # scratch sweep_detail.py: 1.33e-3 (omega 10, case 11) and 1.15e-3 (omega 20, case 10)
    np.testing.assert_allclose(a[0, 3], 1.33e-3, rtol=0.01)
    np.testing.assert_allclose(a[1, 2], 1.15e-3, rtol=0.01)
    np.testing.assert_allclose(L.opening_amplitude(pos, d, lx, ly, 3 * u, 3e-3), a)
