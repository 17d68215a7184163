"""Material -> gains -> fitness, for one material or a batch, with failures recorded not raised.

The gain of case ab is out/(src + in1 + in2), each the amplitude at omega of that particle's x
(the source in the denominator, as published). Port signals are known exactly (kinematic drive),
so only the output is recorded from LAMMPS; the ports' amplitudes come from the same estimator
applied to their prescribed signals, as the published code does.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import spectral
from .engine import LammpsEngine, MaterialRun, SimulationFailed, shared_engine
from .material import Material
from .model import Model
from .render import case_amplitudes
from .score import CASES, WORST, gate_fitness, nandness


@dataclass
class Evaluation:
    status: str  # "ok" | "failed"
    reason: str | None = None
    gains: dict[float, np.ndarray] = field(default_factory=dict)  # omega -> [4] in CASES order
    seconds: float = 0.0
    relaxed: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def fitness(self, omega: float, gate: str = "nand", decimals: int | None = 2) -> float:
        return gate_fitness(self.gains[omega], gate, decimals) if self.ok else WORST

    def nandness(self, omega: float, decimals: int | None = 2) -> float:
        return nandness(self.gains[omega], decimals) if self.ok else float("nan")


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
    if model.spectral == "fft":
        return spectral.fft_amplitude(signals, dt, omega)
    return spectral.projection_amplitude(signals, dt, omega, t0=start * dt)


def gains_from_signals(out: np.ndarray, ports: np.ndarray, model: Model, dt: float, omega: float,
                       start: int) -> np.ndarray:
    """out ``[..., n]`` and ports ``[3, n]`` over the recorded window -> gains ``[...]``."""
    a_out = amplitude(out, model, dt, omega, start)
    a_ports = amplitude(ports, model, dt, omega, start)
    return a_out / a_ports.sum()


def gains_of_run(m: Material, model: Model, run: MaterialRun, omega: float) -> np.ndarray:
    start, stop = model.record_start(), model.steps
    g = []
    for c in CASES:
        cr = run.cases[(omega, c)]
        row = cr.tracked.index(m.output_index)
        ports = port_signals(m, model, run.relaxed, omega, c, start, stop)
        g.append(gains_from_signals(cr.x[row, start:stop], ports, model, run.dt, omega, start))
    return np.array(g)


def material_omegas(m: Material, model: Model, omegas: list[float] | None) -> list[float]:
    if omegas:
        return list(omegas)
    return [m.omega if m.omega is not None else model.omega]


def evaluate(m: Material, model: Model, omegas: list[float] | None = None,
             engine: LammpsEngine | None = None) -> Evaluation:
    """Relax once, run the four cases at every omega, return the gains; never raises on a bad run."""
    engine = engine or shared_engine()
    ws = material_omegas(m, model, omegas)
    t0 = time.perf_counter()
    try:
        run = engine.run_material(m, model, ws)
        gains = {w: gains_of_run(m, model, run, w) for w in ws}
        for w, g in gains.items():
            if not np.all(np.isfinite(g)):
                raise SimulationFailed(f"non-finite gain at omega {w:g}")
    except SimulationFailed as err:
        return Evaluation("failed", str(err), seconds=time.perf_counter() - t0)
    return Evaluation("ok", None, gains, time.perf_counter() - t0, run.relaxed)


def evaluation_record(ev: Evaluation, omega: float, decimals: int | None = 2) -> dict:
    """The JSON line of ``granwork evaluate --json`` for one material at one omega."""
    def clean(v: float):
        return v if math.isfinite(v) else None
    rec = {"status": ev.status, "reason": ev.reason}
    if ev.ok:
        g = ev.gains[omega]
        rec["gains"] = {c: float(v) for c, v in zip(CASES, g)}
        rec["fitness"] = clean(ev.fitness(omega, "nand", decimals))
        rec["nandness"] = clean(ev.nandness(omega, decimals))
    else:
        rec["gains"] = None
        rec["fitness"] = None
        rec["nandness"] = None
    rec["omega"] = omega
    rec["seconds"] = round(ev.seconds, 6)
    return rec
