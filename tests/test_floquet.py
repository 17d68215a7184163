"""Floquet multipliers of the variational equation (granwork.linear.floquet) on systems whose
multipliers are known."""
import math

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from granwork.linear import floquet


def _first_order(K, mass, damping):
    n = len(K)
    return np.block([[np.zeros((n, n)), np.eye(n)], [-K / mass, -damping / mass * np.eye(n)]])


def _sorted(mu):
    return mu[np.lexsort((np.round(mu.imag, 9), np.round(np.abs(mu), 9)))]


def test_constant_stiffness_gives_the_exponential_of_the_first_order_system():
    # K constant: M = expm(A T), A the first-order system; one overdamped mode (k/m < g^2) and
    # underdamped ones, which the symplectic scheme keeps at |mu| = exp(-g T) to round-off
    rng = np.random.default_rng(3)
    n, mass, damping, omega = 6, 1.3, 0.9, 10.0
    Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
    lam = np.array([0.05, 2.0, 9.0, 30.0, 55.0, 80.0])
    K = Q @ np.diag(lam) @ Q.T
    T = 2 * math.pi / omega
    exact = np.linalg.eigvals(scipy.linalg.expm(_first_order(K, mass, damping) * T))
    mu = floquet.multipliers(np.repeat(K[None], 64, axis=0), omega, mass, damping, substeps=4)
    assert mu.shape == (2 * n,)
    assert np.max(np.abs(_sorted(mu) - _sorted(exact))) < 1e-4
    g = damping / (2 * mass)
    under = lam / mass > g * g
    assert np.sum(np.isclose(np.abs(mu), math.exp(-g * T), rtol=0, atol=1e-12)) == 2 * under.sum()
    # Liouville: det M = exp(-n B T / m), exactly for any step
    assert abs(np.prod(mu).real / math.exp(-n * damping * T / mass) - 1) < 1e-12


def test_mathieu_equation_against_an_accurate_integration():
    # y'' + b y' + (a - 2 q cos 2t) y = 0 (period pi, omega = 2), two uncoupled copies: in the
    # first instability tongue (a = 1, q = 0.2: |mu| about exp(pi (q/2 - b/2)) > 1) and outside
    # it (a = 2.5, q = 0.2: every |mu| = exp(-b pi / 2)); the reference by a tight RK45
    omega, b, q = 2.0, 0.05, 0.2
    a = np.array([1.0, 2.5])
    N = 256
    t = np.arange(N) * (2 * math.pi / omega) / N
    K = np.array([np.diag(a - 2 * q * math.cos(2 * s)) for s in t])
    mu = floquet.multipliers(K, omega, 1.0, b, substeps=4)

    def rhs(s, z):
        y, v = z[:2], z[2:]
        return np.concatenate([v, -b * v - (a - 2 * q * math.cos(2 * s)) * y])
    M = np.array([scipy.integrate.solve_ivp(rhs, (0, math.pi), e, rtol=1e-12, atol=1e-12).y[:, -1]
                  for e in np.eye(4)]).T
    exact = np.linalg.eigvals(M)
    assert np.max(np.abs(_sorted(mu) - _sorted(exact))) < 1e-4
    top = np.max(np.abs(exact))
    assert top > 1.1  # unstable: the first copy resonates
    assert abs(floquet.largest_multiplier(K, omega, 1.0, b, substeps=4) / top - 1) < 1e-2
    assert floquet.largest_multiplier(K, omega, 1.0, b, substeps=4) >= np.max(np.abs(mu))
    # the second copy alone is stable, at exp(-b T / 2)
    mu2 = floquet.multipliers(K[:, 1:, 1:], omega, 1.0, b, substeps=4)
    assert np.allclose(np.abs(mu2), math.exp(-b * math.pi / 2), atol=1e-12)


def test_spectral_radius_bound_is_from_above():
    rng = np.random.default_rng(8)
    for _ in range(5):
        A = rng.standard_normal((30, 30)) / 6
        rho = np.max(np.abs(np.linalg.eigvals(A)))
        r = floquet.spectral_radius_bound(A)
        assert rho <= r < rho * 1.02
    assert floquet.spectral_radius_bound(np.zeros((3, 3))) == 0.0


@pytest.mark.parametrize("shape", [(4, 3, 2), (3, 3)])
def test_bad_tangent_is_refused(shape):
    with pytest.raises(ValueError, match="tangent must be"):
        floquet.monodromy(np.zeros(shape), 10.0, 1.0, 1.0)


def test_low_frequency_takes_the_steps_the_stiffest_mode_needs():
    # at omega 1 one step a sample is far past velocity Verlet's limit for k/m = 4000 (h sqrt(k/m)
    # = 6.2; the orbit starts' own tangents reach 4000): the steps are cut until it is stable,
    # and the multipliers are the exponential's
    rng = np.random.default_rng(5)
    n, mass, damping = 5, 1.0, 1.0
    Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
    K = Q @ np.diag([1.0, 40.0, 400.0, 1500.0, 4000.0]) @ Q.T
    for omega in (1.0, 2.0, 3.0):
        T = 2 * math.pi / omega
        exact = np.max(np.abs(np.linalg.eigvals(scipy.linalg.expm(_first_order(K, mass, damping) * T))))
        top = floquet.largest_multiplier(np.repeat(K[None], 64, axis=0), omega, mass, damping)
        assert exact <= top < exact * 1.02


def test_non_finite_or_unphysical_input_is_refused():
    K = np.repeat(np.eye(2)[None], 8, axis=0)
    bad = K.copy()
    bad[3, 0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        floquet.largest_multiplier(bad, 10.0, 1.0, 1.0)
    for omega, mass in ((0.0, 1.0), (-10.0, 1.0), (10.0, 0.0)):
        with pytest.raises(ValueError, match="must be > 0"):
            floquet.monodromy(K, omega, mass, 1.0)


@pytest.mark.parametrize("substeps", [1, 3])
def test_sparse_products_of_a_large_sparse_tangent_give_the_dense_monodromy(monkeypatch, substeps):
    """From floquet.SPARSE_MIN_DOF free DOFs the leapfrog multiplies by each sample's tangent as a
    csr matrix (a packing's tangent: a handful of neighbours a DOF); its monodromy is the dense
    products' to round-off, with samples interpolated between (substeps) and nonzeros that come
    and go over the period (contacts that open)."""
    rng = np.random.default_rng(5)
    nf, N = floquet.SPARSE_MIN_DOF + 10, 16
    base = np.zeros((nf, nf))
    for i in range(nf):
        for j in rng.choice(nf, 4, replace=False):
            base[i, j] = base[j, i] = -rng.uniform(1, 20)
    base[np.arange(nf), np.arange(nf)] = -base.sum(axis=1) + 3
    K = np.array([base * (1 + 0.3 * np.sin(2 * np.pi * s / N)) for s in range(N)])
    K[3:7, 0, 1] = K[3:7, 1, 0] = 0.0  # a contact open for part of the period
    made = []
    real = floquet._SparseSamples
    monkeypatch.setattr(floquet, "_SparseSamples", lambda Am: made.append(1) or real(Am))
    sparse, g = floquet._undamped(K, 12.0, 1.1, 0.4, substeps)
    assert made == [1]
    monkeypatch.setattr(floquet, "SPARSE_MIN_DOF", nf + 1)
    dense, g2 = floquet._undamped(K, 12.0, 1.1, 0.4, substeps)
    assert made == [1]  # the dense products this time
    assert g == g2 and np.abs(sparse - dense).max() <= 1e-12 * np.abs(dense).max()
