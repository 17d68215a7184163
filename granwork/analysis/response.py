"""Time signals and spectra of the four input cases of one material (the paper's Figs. 5 and 6).

LAMMPS engine: the recorded x(t) of the output and the prescribed x(t) of the ports, every step
from 0. Linear engine: the steady state x(t) = x_relaxed + Im(u e^{i omega t}) (no transient).
Spectra are the published estimator's: |rfft(x)|/n over the recorded window (the second half),
on the angular frequencies 2*pi*linspace(0, 1/(2 dt), n//2+1), the DC bin dropped.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from granwork.linear import packing as linear
from granwork.measure.gains import case_gains, port_signals
from granwork.system.material import Material
from granwork.system.model import Model
from granwork.measure.score import CASES, gate_fitness, nandness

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
    """Signals of source, inputs and output in the four cases at ``omega``, their spectra and gains."""
    lat = m.lattice
    model = model.for_omegas(lat, [omega])  # the run the engine makes (recorded window >= min_periods)
    dt = model.timestep(lat)
    steps, start = model.steps, model.record_start()
    t = dt * np.arange(steps)
    idx = [m.source_index, m.input1, m.input2]
    if getattr(engine, "name", "") == "linear":
        relaxed = engine.relax(m, model)
        phase = m.phase if m.phase is not None else model.phase
        H = linear.hessian(relaxed, m.k, lat.diameter, lat.lx, lat.ly, model.mixing, model.contact)
        u = linear.steady_state_cases(H, model.mass, model.damping, [omega], m.source_index, m.input1,
                                      m.input2, model.amplitude, phase)[0]  # [4, n, 2]
        outs = {c: np.imag(u[i, m.output_index, 0] * np.exp(1j * omega * t)) for i, c in enumerate(CASES)}
        maps, _ = engine.gains(m, model, [omega])
        gains = maps[omega][:, 0]
        kind = "linear (steady state)"
    else:
        run = engine.run_material(m, model, [omega], [m.output_index])
        relaxed = run.relaxed
        outs = {c: run.cases[(omega, c)].x[0] - relaxed[m.output_index, 0] for c in CASES}
        gains = case_gains(m, model, relaxed, dt, omega,
                           {c: run.cases[(omega, c)].x for c in CASES})[:, 0]
        kind = "lammps"
    res = Response(omega, dt, start, kind, relaxed, t, gains=np.asarray(gains, float))
    for c in CASES:
        ports = port_signals(m, model, relaxed, omega, c, 0, steps) - relaxed[idx, 0][:, None]
        res.signals[c] = np.vstack([ports, outs[c][None, :]])
        res.freq, res.spectra[c] = spectrum(res.signals[c][:, start:], dt)
    return res
