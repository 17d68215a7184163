"""granwork.bench.accuracy: the truth's own convergence check."""
import math

import numpy as np
import pytest

from granwork.bench import accuracy


def _windows(rate: float, t_end: float = 40.0, lag: float = 12.0, size: float = 0.3) -> np.ndarray:
    # gains 0.4 + size exp(-rate t) averaged over three windows of length lag ending at t_end
    def mean(a, b):
        return 0.4 + size * (math.exp(-rate * a) - math.exp(-rate * b)) / (rate * (b - a))
    return np.array([[mean(t_end - (k + 1) * lag, t_end - k * lag)] * 4 for k in range(3)])


def test_window_uncertainty_is_the_transient_left_in_the_latest_window():
    # held-out material seed 1012 #18 at omega 20 decays at about 0.04 per time unit
    g = _windows(0.04)
    left = abs(g[0, 0] - 0.4) / g[0, 0]
    assert accuracy.window_uncertainty(g) == pytest.approx(left, rel=1e-6)


def test_window_uncertainty_of_a_settled_run_is_tiny_and_of_a_drift_is_large():
    assert accuracy.window_uncertainty(_windows(0.5)) < 1e-6
    drift = np.array([[0.46] * 4, [0.44] * 4, [0.43] * 4])  # the change grows: not settling
    assert accuracy.window_uncertainty(drift) == pytest.approx(0.02 / 0.46 * 0.95 / 0.05)
