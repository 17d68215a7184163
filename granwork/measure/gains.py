"""Recorded signals -> the four gains of a material (pure functions of arrays).

The gain of case ab is out/(src + in1 + in2), each the amplitude at omega of that particle's x
(the source in the denominator, as published). Port signals are known exactly (kinematic drive),
so only the output is recorded from LAMMPS; the ports' amplitudes come from the same estimator
applied to their prescribed signals, as the published code does.
"""
from __future__ import annotations

import numpy as np

from granwork.measure import spectral
from granwork.system.material import Material
from granwork.system.model import Model
from granwork.md.render import case_amplitudes
from granwork.measure.score import CASES


def port_signals(m: Material, model: Model, relaxed: np.ndarray, omega: float, case: str,
                 start: int, stop: int) -> np.ndarray:
    """Prescribed x of source, input1, input2 at steps start..stop-1, shape ``[3, stop-start]``."""
    a1, a2 = case_amplitudes(case, model.amplitude)
    phase = m.phase if m.phase is not None else model.phase
    t = model.timestep(m.lattice) * np.arange(start, stop)
    idx = [m.source_index, m.input1, m.input2]
    amp = np.array([model.amplitude, a1, a2])[:, None]
    ph = np.array([0.0, 0.0, phase])[:, None]
    return relaxed[idx, 0][:, None] + amp * np.sin(omega * t + ph)


def amplitude(signals: np.ndarray, model: Model, dt: float, omega: float, start: int) -> np.ndarray:
    """Amplitude at omega of signals ``[..., n]`` sampled from step ``start``: ``[...]``."""
    if model.spectral == "fft":
        return spectral.fft_amplitude(signals, dt, omega)
    return spectral.projection_amplitude(signals, dt, omega, t0=start * dt)


def gains_from_signals(out: np.ndarray, ports: np.ndarray, model: Model, dt: float, omega: float,
                       start: int) -> np.ndarray:
    """out ``[..., n]`` and ports ``[3, n]`` over the recorded window -> gains ``[...]``."""
    return amplitude(out, model, dt, omega, start) / amplitude(ports, model, dt, omega, start).sum()


def case_gains(m: Material, model: Model, relaxed: np.ndarray, dt: float, omega: float,
               signals: dict[str, np.ndarray]) -> np.ndarray:
    """signals: case -> x ``[k, steps]`` of k tracked particles -> gains ``[4, k]`` (CASES order)."""
    start, stop = model.record_start(), model.steps
    rows = []
    for c in CASES:
        ports = port_signals(m, model, relaxed, omega, c, start, stop)
        rows.append(gains_from_signals(signals[c][:, start:stop], ports, model, dt, omega, start))
    return np.array(rows)
