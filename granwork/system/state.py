"""What an engine hands back: the relaxed packing, and the traces of a driven scene.

Both engines (``granwork.md.engine.LammpsEngine``, ``granwork.linear.engine.LinearEngine``)
have the same two methods: ``relax(m, model) -> Packing`` and
``drive(m, model, packing, scene, tracked) -> Run``. ``granwork.measure.gains.gains`` turns any
``Run`` into gains, so no caller needs to know which engine ran.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from granwork.system.model import Model


@dataclass
class Packing:
    relaxed: np.ndarray  # [n, 2] relaxed positions, x unwrapped around the lattice site
    native: np.ndarray | None = None  # [n, 2] the engine's own copy (LAMMPS: wrapped into the box)
    iterations: int = 0  # FIRE iterations or Newton steps
    seconds: float = 0.0


@dataclass
class Trace:
    """One copy of a scene, for the k tracked particles: time series, or exact phasors."""
    x: np.ndarray | None = None  # [k, steps] x at every step from 0 (recorded or synthesised)
    phasors: dict[float, np.ndarray] | None = None  # omega -> [k] complex, x = x_rel + Im(z e^{i w t})
    discrete: bool = False  # x integrates the discretised equations: the time-step correction applies


@dataclass
class Run:
    packing: Packing
    scene: tuple  # the scene items, one per trace
    tracked: list[int]
    traces: list[Trace]
    model: Model  # the model as run (the recorded window lengthened for the lowest omega)
    seconds: float = 0.0
    meta: dict = field(default_factory=dict)

    @property
    def relaxed(self) -> np.ndarray:
        return self.packing.relaxed
