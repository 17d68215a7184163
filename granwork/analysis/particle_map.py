"""Every particle but the source and the inputs taken as the output (the paper's Figs. 8 and 12).

All particles are recorded in one set of runs (``granwork.evaluation.engine_gains(..., tracked=...)``): the LAMMPS
engine keeps every tracked particle's x from the same four runs per frequency, the linear engine
solves every particle at once. Nothing is rerun per particle.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from granwork.evaluation import engine_gains
from granwork.system.material import Material
from granwork.system.model import Model
from granwork.measure.score import gate_fitness, nandness


@dataclass
class ParticleMap:
    omegas: list[float]
    particles: np.ndarray  # [p] particle indices taken as outputs
    gains: dict[float, np.ndarray] = field(default_factory=dict)  # omega -> [p, 4]
    fitness: dict[float, np.ndarray] = field(default_factory=dict)  # omega -> [p]
    nandness: dict[float, np.ndarray] = field(default_factory=dict)  # omega -> [p]
    relaxed: np.ndarray | None = None

    def best(self, omega: float) -> int:
        """The particle with the lowest F at omega (ties: the lowest index)."""
        return int(self.particles[int(np.argmin(self.fitness[omega]))])


def candidate_outputs(m: Material) -> np.ndarray:
    """Particles that can serve as the output: all but the source and the two inputs."""
    return np.setdiff1d(np.arange(m.n), [m.source_index, m.input1, m.input2])


def particle_map(m: Material, model: Model, omegas, engine) -> ParticleMap:
    ws = [float(w) for w in omegas]
    parts = candidate_outputs(m)
    maps, relaxed = engine_gains(engine, m, model, ws, tracked=[int(i) for i in parts])
    res = ParticleMap(ws, parts, relaxed=relaxed)
    for w in ws:
        g = np.asarray(maps[w]).T  # [p, 4]
        res.gains[w] = g
        res.fitness[w] = np.array([gate_fitness(x, "nand", model.rounding) for x in g])
        res.nandness[w] = np.array([nandness(x, model.rounding) for x in g])
    return res
