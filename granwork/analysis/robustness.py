"""Gains under white Gaussian noise on the input signals (the paper's Fig. 13).

Noise model (as the published robustness code): every step, the prescribed x of each input
carrying a 1 gets an independent Gaussian displacement of standard deviation sigma; the source
stays clean unless ``noisy_source``; an input carrying a 0 is held (it has no signal to be noisy).
The gains are measured with the noise present: the spectral estimator at omega on the output
and on the noisy port signals (the denominator), as published.

SNR = 10 log10(P_signal / P_noise), P_noise = sigma^2, with P_signal
* ``standard``: A^2/2, the power of A sin(omega t);
* ``published``: mean over the run of A sin(omega t_n), what the published code computes (not a
  power: it is a small, length-valued number, so its SNR axis is shifted from the standard one).

Noise arrays are drawn in Python from ``numpy.random.SeedSequence(seed, spawn_key=(trial,))``
(standard normal, scaled by sigma): a trial sees the same realisation at every SNR, and results
do not depend on the SNR grid. The LAMMPS engine receives them as vector variables (numbers
only) indexed by step (``render.Drive``). The linear engine applies the packing's transfer
functions to them (FFT, zero-padded: a causal response from rest) on top of the steady state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from granwork.linear import packing as linear
from granwork.md.engine import SimulationFailed
from granwork.measure.gains import gains_from_signals, port_signals
from granwork.system.material import Material
from granwork.system.model import Model
from granwork.md.render import Drive
from granwork.measure.score import CASES, gate_fitness, nandness

DEFINITIONS = ("standard", "published")


def signal_power(definition: str, amplitude: float, omega: float, dt: float, steps: int) -> float:
    """P_signal of a port carrying A sin(omega t) under ``definition`` (see the module doc)."""
    if definition == "standard":
        return amplitude ** 2 / 2
    if definition == "published":
        return float(np.mean(amplitude * np.sin(omega * dt * np.arange(steps))))
    raise ValueError(f"definition must be one of {DEFINITIONS}, got {definition!r}")


def noise_sigma(snr_db: float, power: float) -> float:
    """Standard deviation of the noise for ``snr_db`` against ``power`` (> 0)."""
    if not power > 0:
        raise ValueError(f"the signal power is {power:.3g}, not > 0: no SNR can be defined")
    return math.sqrt(power / 10 ** (snr_db / 10))


def standard_noise(seed: int, trial: int, steps: int) -> np.ndarray:
    """Standard-normal noise ``[4, 3, steps]`` (cases x source/input1/input2) of one trial; step 0
    is zero (the run starts at the relaxed place)."""
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(trial),)))
    z = rng.standard_normal((len(CASES), 3, steps))
    z[..., 0] = 0.0
    return z


def _noisy_ports(m: Material, case: str, noisy_source: bool) -> list[tuple[int, int]]:
    """(row in [source, input1, input2], particle) of the ports that take noise in ``case``."""
    out = [(0, m.source_index)] if noisy_source else []
    return out + [(r, p) for r, (bit, p) in enumerate(zip(case, (m.input1, m.input2)), start=1) if bit == "1"]


@dataclass
class Robustness:
    omega: float
    definition: str
    snrs: np.ndarray  # [s] dB
    sigmas: np.ndarray  # [s]
    seed: int
    noisy_source: bool
    gains: np.ndarray  # [s, trials, 4], nan where a trial failed
    reasons: dict[tuple[int, int], str] = field(default_factory=dict)  # (snr index, trial) -> failure
    noiseless: np.ndarray | None = None  # [4] the engine's gains without noise

    @property
    def fitness(self) -> np.ndarray:  # [s, trials]
        return np.array([[gate_fitness(g) if np.all(np.isfinite(g)) else np.nan for g in row]
                         for row in self.gains])

    @property
    def nandness(self) -> np.ndarray:  # [s, trials]; inf where G11 rounds to 0
        return np.array([[nandness(g) if np.all(np.isfinite(g)) else np.nan for g in row]
                         for row in self.gains])

    def summary(self) -> list[dict]:
        """Per SNR: mean and standard deviation over the trials that ran (failed ones counted)."""
        rows = []
        nand, fit = self.nandness, self.fitness
        for i, s in enumerate(self.snrs):
            g = self.gains[i]
            ok = np.all(np.isfinite(g), axis=1)
            mf = nand[i][np.isfinite(nand[i])]
            rows.append({
                "snr": float(s), "sigma": float(self.sigmas[i]), "trials": int(g.shape[0]),
                "failed": int((~ok).sum()),
                "gains_mean": {c: float(np.mean(g[ok, j])) if ok.any() else None for j, c in enumerate(CASES)},
                "gains_std": {c: float(np.std(g[ok, j])) if ok.any() else None for j, c in enumerate(CASES)},
                "fitness_mean": float(np.mean(fit[i][ok])) if ok.any() else None,
                "fitness_std": float(np.std(fit[i][ok])) if ok.any() else None,
                "nandness_mean": float(np.mean(mf)) if mf.size else None,
                "nandness_std": float(np.std(mf)) if mf.size else None,
                "nandness_infinite": int(np.isposinf(nand[i]).sum()),
            })
        return rows


def _gains(m, model, relaxed, omega, outs, noise_rows):
    """outs: case -> output x [steps]; noise_rows: case -> [3, steps] -> gains [4]."""
    dt, start, steps = model.timestep(m.lattice), model.record_start(), model.steps
    g = []
    for c in CASES:
        ports = port_signals(m, model, relaxed, omega, c, start, steps) + noise_rows[c][:, start:]
        g.append(float(gains_from_signals(outs[c][start:], ports, model, dt, omega, start)))
    return np.array(g)


class _LammpsTrials:
    def __init__(self, m, model, omega, engine):
        self.m, self.model, self.omega, self.engine = m, model, omega, engine
        self.scene0 = tuple(Drive(c, omega) for c in CASES)
        self.run = engine.relax(m, model, self.scene0)
        self.relaxed = self.run.relaxed

    def __call__(self, noise_rows: dict[str, np.ndarray], ports_of: dict[str, list]) -> np.ndarray:
        m, w = self.m, self.omega
        scene = tuple(Drive(c, w, noise={p: noise_rows[c][r] for r, p in ports_of[c]}) for c in CASES)
        self.engine.drive(m, self.model, self.run, scene, [m.output_index])
        outs = {c: self.run.cases[(w, c)].x[0] for c in CASES}
        return _gains(m, self.model, self.relaxed, w, outs, noise_rows)


class _LinearTrials:
    """Steady state at omega plus the causal linear response to the noise (transfer functions)."""

    def __init__(self, m, model, omega, engine):
        self.m, self.model, self.omega = m, model, omega
        lat = m.lattice
        self.relaxed = engine.relax(m, model)
        H = linear.hessian(self.relaxed, m.k, lat.diameter, lat.lx, lat.ly, model.mixing, model.contact)
        phase = m.phase if m.phase is not None else model.phase
        dt, steps = model.timestep(lat), model.steps
        t = dt * np.arange(steps)
        u = linear.steady_state_cases(H, model.mass, model.damping, [omega], m.source_index, m.input1,
                                      m.input2, model.amplitude, phase)[0]
        out = m.output_index
        self.clean = {c: self.relaxed[out, 0] + np.imag(u[i, out, 0] * np.exp(1j * omega * t))
                      for i, c in enumerate(CASES)}
        self.nfft = 2 * steps  # zero padding: linear (not circular) convolution from rest
        freqs = 2 * np.pi * np.fft.rfftfreq(self.nfft, dt)
        ports = [m.source_index, m.input1, m.input2]
        self.transfer = np.array([linear.steady_state(H, model.mass, model.damping, w, ports, np.eye(3))[2 * out]
                                  for w in freqs])  # [f, 3]: output x per unit x of each port

    def __call__(self, noise_rows, ports_of) -> np.ndarray:
        steps = self.model.steps
        outs = {}
        for c in CASES:
            spec = np.fft.rfft(noise_rows[c], self.nfft, axis=-1)  # [3, f]
            resp = np.fft.irfft((self.transfer.T * spec).sum(axis=0), self.nfft)[:steps]
            outs[c] = self.clean[c] + resp
        return _gains(self.m, self.model, self.relaxed, self.omega, outs, noise_rows)


def robustness(m: Material, model: Model, omega: float, snrs, trials: int, engine, seed: int = 0,
               definition: str = "standard", noisy_source: bool = False, progress=None) -> Robustness:
    """Gains ``[s, trials, 4]`` at each SNR (dB) over ``trials`` noise realisations.

    A trial that the engine cannot finish (the packing rearranges or blows up under strong
    noise) is recorded with nan gains and its reason, never raised.
    """
    model = model.for_omegas(m.lattice, [omega])  # the run the engine makes
    dt, steps = model.timestep(m.lattice), model.steps
    power = signal_power(definition, model.amplitude, omega, dt, steps)
    sigmas = np.array([noise_sigma(s, power) for s in snrs])
    runner = (_LinearTrials if getattr(engine, "name", "") == "linear" else _LammpsTrials)(m, model, omega, engine)
    ports_of = {c: _noisy_ports(m, c, noisy_source) for c in CASES}
    noiseless = engine.gains(m, model, [omega])[0][omega][:, 0]
    res = Robustness(float(omega), definition, np.asarray(snrs, float), sigmas, int(seed), noisy_source,
                     np.full((len(sigmas), trials, len(CASES)), np.nan), noiseless=np.asarray(noiseless))
    base = [standard_noise(seed, k, steps) for k in range(trials)]
    for i, sigma in enumerate(sigmas):
        for k in range(trials):
            rows = {}
            for ci, c in enumerate(CASES):
                r = np.zeros((3, steps))
                for row, _ in ports_of[c]:
                    r[row] = sigma * base[k][ci, row]
                rows[c] = r
            try:
                g = runner(rows, ports_of)
                if not np.all(np.isfinite(g)):
                    raise SimulationFailed("non-finite gain")
                res.gains[i, k] = g
            except SimulationFailed as err:
                res.reasons[(i, k)] = str(err)
            if progress:
                progress(i, k)
    return res
