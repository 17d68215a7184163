"""Material -> engine -> gains -> fitness, with failures recorded, never raised.

Every command goes through ``run_scene`` (relax, then drive a scene) and
``granwork.measure.gains.gains`` (the run's gains, with the model's corrections), whichever
engine: ``make_engine("lammps")`` (MD) or ``make_engine("linear")`` (frequency domain).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from granwork.errors import SimulationFailed
from granwork.measure import gains as gains_mod
from granwork.measure.score import CASES, WORST, gate_fitness, nandness
from granwork.system.drive import Scene, full_scene
from granwork.system.material import Material
from granwork.system.model import Model
from granwork.adaptive import run_scene  # noqa: F401  (the one way to drive a scene; used below)


@dataclass
class Evaluation:
    status: str  # "ok" | "failed"
    reason: str | None = None
    gains: dict[float, np.ndarray] = field(default_factory=dict)  # omega -> [4] in CASES order
    seconds: float = 0.0
    relaxed: np.ndarray | None = None
    correction: dict[float, np.ndarray] | None = None  # omega -> [4] added to the run's own gains
    # omega -> the run's own estimate of its worst gain error against the converged model,
    # |G - G_conv| / max(G_conv, 0.1) (granwork.adaptive, granwork.measure.errors)
    error_estimate: dict[float, float] | None = None
    passes: int = 1  # driven runs it took (adaptive fidelity: more where contacts open)
    engine: str | None = None  # the engine that produced the gains (auto: linear or lammps)
    # omega -> {case: how its MD run started} where a case started on its nonlinear orbit or fell
    # back from it ("orbit", "orbit (restarted)", "linear", "linear (harmonic balance did not converge)",
    # "orbit (period doubled)", "orbit (restarted, period doubled)", "linear (orbit
    # unstable)"; Model.orbit_start, orbit.initial_states)
    start: dict[float, dict[str, str]] | None = None
    # omega -> {"settle", "record", "dt_ratio"} of the run its gains come from, where it was run again
    # (Model.adaptive, Model.rerun_above): render with these to reproduce them; "cases": the cases
    # whose gains come from it (the others' from the first run: adaptive.rerun_cases)
    reruns: dict[float, dict] | None = None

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


def engine_gains(engine, m: Material, model: Model, omegas: list[float],
                 tracked: list[int] | None = None) -> tuple[dict[float, np.ndarray], np.ndarray]:
    """Gains ``{omega: [4, k]}`` of the k tracked particles (default: the output) from one
    relaxation and the four cases at every omega, and the relaxed positions ``[n, 2]``."""
    run = run_scene(engine, m, model, full_scene(omegas), tracked)
    return gains_mod.gains(m, run, omegas), run.relaxed


def _checked(m: Material, engine, model: Model, omegas, scene: Scene) -> Evaluation:
    from granwork import adaptive
    t0 = time.perf_counter()
    try:
        run, raw, corr, estimate, passes, reruns = adaptive.measure(engine, m, model, scene)
        raw = {w: raw[w] for w in omegas}
        correction = {w: corr[w][:, 0] for w in omegas} if corr else None
        gains = {w: g[:, 0] + (correction[w] if correction else 0.0) for w, g in raw.items()}
        for w, g in gains.items():
            if not np.isfinite(g).all():
                raise SimulationFailed(f"non-finite gain at omega {w:g}")
    except SimulationFailed as err:
        return Evaluation("failed", str(err), seconds=time.perf_counter() - t0)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as err:
        # a candidate the estimators cannot score must not stop a batch or an evolution
        return Evaluation("failed", f"scoring failed: {err}", seconds=time.perf_counter() - t0)
    return Evaluation("ok", None, gains, time.perf_counter() - t0, run.relaxed, correction,
                      {w: float(estimate[w]) for w in omegas}, passes, run.meta.get("engine", getattr(engine, "name", None)),
                      _starts(run, omegas),
                      {w: {"settle": r.settle, "record": r.record, "dt_ratio": r.dt_ratio,
                           "cases": [c for c, s in zip(CASES, sel) if s]}
                       for w, (r, sel) in reruns.items() if w in omegas} or None)


def _starts(run, omegas) -> dict | None:
    """``Evaluation.start`` from the run's per-copy labels (omegas where every case started on
    the linear state are left out)."""
    labels = run.meta.get("orbit_start")
    if not labels:
        return None
    out: dict = {}
    for item, label in zip(run.scene, labels):
        out.setdefault(float(item[1]), {})[item[0]] = label
    out = {w: v for w, v in out.items() if w in omegas and any(x != "linear" for x in v.values())}
    return out or None


def evaluate(m: Material, model: Model, omegas: list[float] | None = None, engine=None) -> Evaluation:
    """Relax once, run the four cases at every omega, return the gains; never raises on a bad run."""
    engine = engine or make_engine("lammps")
    ws = material_omegas(m, model, omegas)
    return _checked(m, engine, model, ws, full_scene(ws))


def evaluate_simultaneous(m: Material, model: Model, omegas, engine=None) -> Evaluation:
    """Like ``evaluate`` but with every omega in one run per case: the source and the inputs
    carrying a 1 move with the sum of the sines, each gate read at its own frequency."""
    from granwork.system.drive import Drive
    ws = [float(w) for w in omegas]
    if len(set(ws)) != len(ws):
        raise ValueError(f"the frequencies must differ, got {ws}")
    scene = tuple(Drive(c, ws[0], extra_omegas=ws[1:]) for c in CASES)
    return _checked(m, engine or make_engine("lammps"), model, ws, scene)


def make_engine(name: str):
    """The engine named by ``--engine``: ``lammps`` (this process's one LAMMPS instance) or a new
    ``linear`` one."""
    if name == "lammps":
        from granwork.md.engine import shared_engine
        return shared_engine()
    if name == "linear":
        from granwork.linear.engine import LinearEngine
        return LinearEngine()
    if name == "harmonic":
        from granwork.linear.harmonic_engine import HarmonicEngine
        return HarmonicEngine()
    raise ValueError(f"unknown engine {name!r}")


def evaluation_record(ev: Evaluation, omega: float, decimals: int | None = 2) -> dict:
    """The JSON line of ``granwork evaluate --json`` for one material at one omega."""
    def clean(v: float):
        return v if math.isfinite(v) else None
    rec = {"status": ev.status, "reason": ev.reason}
    if ev.ok:
        g = ev.gains[omega]
        rec["gains"] = {c: float(v) for c, v in zip(CASES, g)}
        if ev.correction is not None:
            # reported = what the run shows + the linear time-step correction (model.linear_correction)
            dg = ev.correction[omega]
            rec["md_gains"] = {c: float(v - d) for c, v, d in zip(CASES, g, dg)}
            rec["correction"] = {c: float(d) for c, d in zip(CASES, dg)}
        if ev.error_estimate is not None:
            rec["error_estimate"] = ev.error_estimate[omega]
        if ev.start is not None and omega in ev.start:
            rec["start"] = ev.start[omega]
        if ev.reruns and omega in ev.reruns:
            rec["rerun"] = ev.reruns[omega]
        rec["fitness"] = clean(ev.fitness(omega, "nand", decimals))
        rec["nandness"] = clean(ev.nandness(omega, decimals))
    else:
        rec["gains"] = None
        rec["fitness"] = None
        rec["nandness"] = None
    rec["omega"] = omega
    rec["seconds"] = round(ev.seconds, 6)
    return rec
