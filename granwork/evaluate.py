"""Material -> gains -> fitness through an engine, with failures recorded, never raised."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from granwork.md.engine import SimulationFailed, shared_engine
from granwork.system.material import Material
from granwork.system.model import Model
from granwork.measure.score import CASES, WORST, gate_fitness, nandness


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


def material_omegas(m: Material, model: Model, omegas: list[float] | None) -> list[float]:
    if omegas:
        return list(omegas)
    return [m.omega if m.omega is not None else model.omega]


def evaluate(m: Material, model: Model, omegas: list[float] | None = None,
             engine=None) -> Evaluation:
    """Relax once, run the four cases at every omega, return the gains; never raises on a bad run."""
    engine = engine or shared_engine()
    ws = material_omegas(m, model, omegas)
    t0 = time.perf_counter()
    try:
        maps, relaxed = engine.gains(m, model, ws)
        gains = {w: g[:, 0] for w, g in maps.items()}
        for w, g in gains.items():
            if not np.all(np.isfinite(g)):
                raise SimulationFailed(f"non-finite gain at omega {w:g}")
    except SimulationFailed as err:
        return Evaluation("failed", str(err), seconds=time.perf_counter() - t0)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as err:
        # a candidate the estimators cannot score must not stop a batch or an evolution
        return Evaluation("failed", f"scoring failed: {err}", seconds=time.perf_counter() - t0)
    return Evaluation("ok", None, gains, time.perf_counter() - t0, relaxed)


def make_engine(name: str):
    """The engine named by ``--engine``: ``lammps`` (this process's shared one) or ``linear``."""
    if name == "lammps":
        return shared_engine()
    if name == "linear":
        from granwork.linear.engine import LinearEngine
        return LinearEngine()
    raise ValueError(f"unknown engine {name!r}")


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
