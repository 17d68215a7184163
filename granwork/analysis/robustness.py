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
only) indexed by step (``granwork.system.drive.Drive``). The linear engine applies the packing's transfer
functions to them (FFT, zero-padded: a causal response from rest) on top of the steady state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from granwork.errors import SimulationFailed
from granwork.evaluation import run_scene
from granwork.measure import gains as gains_mod
from granwork.system.drive import Drive, full_scene
from granwork.system.material import Material
from granwork.system.model import Model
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
    packing = engine.relax(m, model)
    ports_of = {c: _noisy_ports(m, c, noisy_source) for c in CASES}
    clean = run_scene(engine, m, model, full_scene([omega]), packing=packing)
    noiseless = gains_mod.gains(m, clean, [omega])[omega][:, 0]
    res = Robustness(float(omega), definition, np.asarray(snrs, float), sigmas, int(seed), noisy_source,
                     np.full((len(sigmas), trials, len(CASES)), np.nan), noiseless=np.asarray(noiseless))
    base = [standard_noise(seed, k, steps) for k in range(trials)]
    for i, sigma in enumerate(sigmas):
        for k in range(trials):
            scene = tuple(Drive(c, omega, noise={p: sigma * base[k][ci, row] for row, p in ports_of[c]})
                          for ci, c in enumerate(CASES))
            try:
                run = engine.drive(m, model, packing, scene, [m.output_index])
                g = gains_mod.gains(m, run, [omega])[omega][:, 0]
                if not np.all(np.isfinite(g)):
                    raise SimulationFailed("non-finite gain")
                res.gains[i, k] = g
            except SimulationFailed as err:
                res.reasons[(i, k)] = str(err)
            if progress:
                progress(i, k)
    return res
