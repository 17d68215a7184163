"""Time signals and spectra of the four input cases of one material (the paper's Figs. 5 and 6).

LAMMPS engine: the recorded x(t) of the output and the prescribed x(t) of the ports, every step
from 0. Linear engine: the steady state x(t) = x_relaxed + Im(u e^{i omega t}) (no transient).
Spectra are the published estimator's: |rfft(x)|/n over the recorded window (the second half),
on the angular frequencies 2*pi*linspace(0, 1/(2 dt), n//2+1), the DC bin dropped.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from granwork.evaluation import run_scene
from granwork.measure import gains as gains_mod
from granwork.system.drive import full_scene, port_signals
from granwork.system.material import Material
from granwork.system.model import Model
from granwork.measure.score import gate_fitness, nandness

PORT_NAMES = ("source", "input1", "input2", "output")


@dataclass
class Response:
    omega: float
    dt: float
    start: int  # first step of the recorded window
    engine: str
    relaxed: np.ndarray  # [n, 2]
    t: np.ndarray  # [steps] time of each step
    signals: dict[str, np.ndarray] = field(default_factory=dict)  # case -> [4, steps] (PORT_NAMES), x - x_relaxed
    gains: np.ndarray | None = None  # [4] CASES order, as the engine reports them
    freq: np.ndarray | None = None  # [f] angular frequencies of the spectrum (DC dropped)
    spectra: dict[str, np.ndarray] = field(default_factory=dict)  # case -> [4, f]

    @property
    def fitness(self) -> float:
        return gate_fitness(self.gains)

    @property
    def nandness(self) -> float:
        return nandness(self.gains)


def spectrum(x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Published magnitude spectrum of ``x`` ``[..., n]``: (omega ``[f]``, |X|/n ``[..., f]``), DC dropped."""
    x = np.asarray(x, float)
    n = x.shape[-1]
    mag = np.abs(np.fft.rfft(x, axis=-1)) / n
    freq = 2 * np.pi * np.linspace(0, 1 / (2 * dt), n // 2 + 1)
    return freq[1:], mag[..., 1:]


def response(m: Material, model: Model, omega: float, engine) -> Response:
    """Signals of source, inputs and output in the four cases at ``omega``, their spectra and gains
    (the gains ``granwork evaluate`` reports: same run, same ``measure.gains.gains``)."""
    run = run_scene(engine, m, model, full_scene([omega]))
    model = run.model  # the run the engine made (recorded window >= min_periods)
    lat = m.lattice
    dt = model.timestep(lat)
    steps, start = model.steps, model.record_start()
    t = dt * np.arange(steps)
    relaxed = run.relaxed
    phase = m.phase if m.phase is not None else model.phase
    idx = [m.source_index, m.input1, m.input2]
    gains = gains_mod.gains(m, run, [omega])[omega][:, 0]
    outs, exact = {}, False
    for item, trace in zip(run.scene, run.traces):
        if trace.x is not None:
            outs[item[0]] = trace.x[0] - relaxed[m.output_index, 0]
        else:  # exact steady state: no transient to show
            outs[item[0]] = np.imag(trace.phasors[omega][0] * np.exp(1j * omega * t))
            exact = True
    res = Response(omega, dt, start, "linear (steady state)" if exact else "lammps", relaxed, t,
                   gains=np.asarray(gains, float))
    for item in run.scene:
        c = item[0]
        ports = port_signals(idx, relaxed[idx, 0], item, model.amplitude, phase, dt, 0, steps) - relaxed[idx, 0][:, None]
        res.signals[c] = np.vstack([ports, outs[c][None, :]])
        res.freq, res.spectra[c] = spectrum(res.signals[c][:, start:], dt)
    return res
