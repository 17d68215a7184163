"""Amplitude of a sampled signal at one angular frequency.

Two estimators:
* ``fft_amplitude``: the published one. |rfft(x)|/n on the bins 2*pi*linspace(0, 1/(2 dt), n//2+1),
  DC bin dropped, the magnitude linearly interpolated between the two bins around omega.
* ``projection_amplitude``: least-squares fit of c + a cos(wt) + b sin(wt) over the longest whole
  number of periods at the end of the window; exact for a pure sinusoid, no leakage from the DC offset.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np


def fft_amplitude(signals: np.ndarray, dt: float, omega: float) -> np.ndarray:
    """signals ``[..., n]`` -> amplitudes ``[...]`` at ``omega`` (published interpolated FFT)."""
    x = np.asarray(signals, dtype=float)
    n = x.shape[-1]
    mag = np.abs(np.fft.rfft(x, axis=-1)) / n
    freq = 2 * np.pi * np.linspace(0, 1 / (2 * dt), n // 2 + 1)
    mag, freq = mag[..., 1:], freq[1:]
    above = np.nonzero(freq > omega)[0]
    if above.size == 0 or above[0] == 0:
        raise ValueError(f"omega {omega} is outside the FFT's bins ({freq[0]:.4g} to {freq[-1]:.4g})")
    i = above[0]
    w = (omega - freq[i - 1]) / (freq[i] - freq[i - 1])
    return mag[..., i - 1] + (mag[..., i] - mag[..., i - 1]) * w


def whole_periods(n: int, dt: float, omega: float) -> int:
    """Samples in the longest whole number of periods that fits ``n`` samples (at least one)."""
    per_period = 2 * math.pi / (omega * dt)
    periods = math.floor(n / per_period)
    if periods < 1:
        raise ValueError(f"the window of {n} samples is shorter than one period at omega {omega}")
    return max(2, int(round(periods * per_period)))


def projection_amplitude(signals: np.ndarray, dt: float, omega: float, t0: float = 0.0) -> np.ndarray:
    """signals ``[..., n]`` sampled at t0 + j*dt -> amplitudes ``[...]`` of the omega component."""
    return np.abs(projection_phasor(signals, dt, omega, t0))


@lru_cache(maxsize=32)  # a few bases a model (window, halves, omegas); each [3, m] floats
def _projector(first: int, n: int, dt: float, omega: float, t0: float) -> np.ndarray:
    """``[3, n - first]``: the least-squares solution operator of c + a cos(wt) + b sin(wt) on the
    samples t0 + j*dt, j = first ... n - 1.
    A run reads its window many times with one basis (every tracked signal, the ports, both halves
    and the whole of the window, each case): one SVD serves them all, where lstsq made one a call."""
    t = t0 + dt * np.arange(first, n)
    basis = np.column_stack([np.ones(n - first), np.cos(omega * t), np.sin(omega * t)])
    op = np.linalg.pinv(basis)
    op.flags.writeable = False
    return op


def projection_phasor(signals: np.ndarray, dt: float, omega: float, t0: float = 0.0) -> np.ndarray:
    """Complex amplitude ``[...]`` with x(t) ~ c + Re(z * exp(i omega t)) (t0 + j*dt sampling)."""
    x = np.asarray(signals, dtype=float)
    n = x.shape[-1]
    m = whole_periods(n, dt, omega)
    op = _projector(n - m, n, float(dt), float(omega), float(t0))
    coef = x[..., n - m:].reshape(-1, m) @ op[1:].T  # [signals, 2]: the cos and sin coefficients
    z = coef[:, 0] - 1j * coef[:, 1]
    return z.reshape(x.shape[:-1])
