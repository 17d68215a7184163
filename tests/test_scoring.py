"""Spectral estimators and fitness, LAMMPS-free."""
import numpy as np
import pytest

from granwork.measure import spectral
from granwork.measure.score import GATES, WORST, gate_fitness, nandness


def test_fft_amplitude_matches_a_direct_published_computation():
    dt, n, w = 0.002638, 5000, 10.0
    t = dt * np.arange(n)
    x = 0.3 + 2e-4 * np.sin(w * t + 0.4)
    mag = np.abs(np.fft.rfft(x)) / n
    freq = 2 * np.pi * np.linspace(0, 1 / (2 * dt), n // 2 + 1)
    mag, freq = mag[1:], freq[1:]
    i = np.where(freq > w)[0][0]
    expected = mag[i - 1] + (mag[i] - mag[i - 1]) * (w - freq[i - 1]) / (freq[i] - freq[i - 1])
    assert spectral.fft_amplitude(x, dt, w) == pytest.approx(expected, rel=1e-14)
    batch = spectral.fft_amplitude(np.vstack([x, 2 * x]), dt, w)
    assert batch.shape == (2,) and batch[1] == pytest.approx(2 * expected, rel=1e-13)


def test_projection_is_exact_for_a_sinusoid_with_offset():
    dt, w = 0.0013, 20.0
    t = 7.0 + dt * np.arange(4000)
    x = 0.25 + 3e-4 * np.sin(w * t - 1.1)
    assert spectral.projection_amplitude(x, dt, w, t0=7.0) == pytest.approx(3e-4, rel=1e-9)
    z = spectral.projection_phasor(x, dt, w, t0=7.0)
    assert np.angle(z) == pytest.approx(-1.1 - np.pi / 2, abs=1e-8)


def test_cached_projection_is_the_least_squares_fit_of_each_window():
    # the projector is reused across calls (one SVD a basis); every window, start time and batch
    # shape must still get its own least-squares fit, as np.linalg.lstsq gives it
    rng = np.random.default_rng(7)
    for n, t0, dt, w in ((2274, 4.0, 0.0026, 10.0), (2274, 4.0, 0.0026, 10.0), (1137, 4.0, 0.0026, 10.0),
                         (2274, 9.5, 0.0026, 10.0), (3000, 0.0, 0.0026, 10.0), (2274, 4.0, 0.0013, 10.0),
                         (2274, 4.0, 0.0026, 20.0)):
        x = 0.3 + rng.normal(0, 1e-4, (3, 2, n))
        z = spectral.projection_phasor(x, dt, w, t0=t0)
        m = spectral.whole_periods(n, dt, w)
        t = t0 + dt * np.arange(n - m, n)
        basis = np.column_stack([np.ones(m), np.cos(w * t), np.sin(w * t)])
        coef, *_ = np.linalg.lstsq(basis, x[..., n - m:].reshape(-1, m).T, rcond=None)
        assert z.shape == (3, 2)
        np.testing.assert_allclose(z.ravel(), coef[1] - 1j * coef[2], rtol=1e-10, atol=1e-17)


def test_published_fitness_rounds_gains_first():
    g = np.array([1.0355, 1.1536, 0.8584, 0.1533])  # REFERENCE.md: F = 0.15
    assert gate_fitness(g, "nand") == 0.15
    assert gate_fitness(g, "nand", decimals=None) == pytest.approx(0.1536)
    assert nandness(g) == pytest.approx(1.04 * 1.15 * 0.86 / 0.15)
    assert gate_fitness(np.array([0.0, 1.0, 1.0, 0.0]), "xor") == 0.0
    assert gate_fitness(np.array([np.nan, 1, 1, 0]), "nand") == WORST
    assert set(GATES) == {"nand", "and", "or", "nor", "xor", "xnor"}
