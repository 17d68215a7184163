"""The LAMMPS side: one in-process LAMMPS instance per process that relaxes a material and runs
its driven cases from the rendered input text, handing back the recorded trajectories.

Nothing here steps the simulation from Python: each case is one ``run`` whose per-step positions
are kept by ``fix vector`` and read back at the end in one call per tracked particle.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import render
from .material import Material
from .model import Model
from .score import CASES


class SimulationFailed(RuntimeError):
    """A candidate that cannot be scored (LAMMPS error, lost atoms, non-finite or runaway output)."""


@dataclass
class CaseRun:
    case: str
    omega: float
    tracked: list[int]
    x: np.ndarray  # [len(tracked), steps] unwrapped x of the tracked particles, every step from 0
    seconds: float


@dataclass
class MaterialRun:
    relaxed: np.ndarray  # [n, 2] relaxed positions (x unwrapped around the lattice)
    fire_iterations: int
    dt: float
    cases: dict[tuple[float, str], CaseRun] = field(default_factory=dict)
    relax_seconds: float = 0.0


def _unwrap(x: np.ndarray, period: float) -> np.ndarray:
    """Undo the periodic wrap of x along the last axis (steps are far below half a box)."""
    jumps = np.round(np.diff(x, axis=-1) / period)
    return x - period * np.concatenate([np.zeros(x.shape[:-1] + (1,)), np.cumsum(jumps, axis=-1)], axis=-1)


def _lammps_message(err: Exception) -> str:
    text = str(err).strip().splitlines()
    msg = text[0] if text else type(err).__name__
    return msg.replace("ERROR: ", "LAMMPS: ", 1)


class LammpsEngine:
    """Reusable LAMMPS instance (``-screen none -log none``) on ``MPI.COMM_SELF``."""

    def __init__(self):
        self._lmp = None
        self._clock = 0  # next unused timestep (see run_case)

    @property
    def lmp(self):
        if self._lmp is None:
            from mpi4py import MPI  # loads libmpi for the lammps wheel (STACK.md)
            import lammps
            self._lmp = lammps.lammps(cmdargs=["-screen", "none", "-log", "none", "-nocite"], comm=MPI.COMM_SELF)
        return self._lmp

    def version(self) -> int:
        return self.lmp.version()

    def close(self) -> None:
        if self._lmp is not None:
            self._lmp.close()
            self._lmp = None

    def _commands(self, text: str) -> None:
        try:
            self.lmp.commands_string(text)
        except Exception as err:  # LAMMPS errors arrive as plain Exception
            self.close()  # a half-run instance is not trusted again
            raise SimulationFailed(_lammps_message(err)) from None

    def relax(self, m: Material, model: Model) -> MaterialRun:
        t0 = time.perf_counter()
        self._commands("clear\n" + render.system(m, model) + "\n" + render.relax(m, model))
        lmp = self.lmp
        n = m.n
        x = np.array(lmp.numpy.extract_atom("x")[:n, :2])
        f = np.array(lmp.numpy.extract_atom("f")[:n, :2])
        ids = np.array(lmp.numpy.extract_atom("id")[:n])
        order = np.argsort(ids)
        x, f = x[order], f[order]
        if not np.all(np.isfinite(x)):
            raise SimulationFailed("relaxation gave non-finite positions")
        if not np.max(np.abs(f)) < render.fire_component_tolerance(model) * (1 + 1e-9):
            raise SimulationFailed(f"relaxation did not converge (max |F| component {np.max(np.abs(f)):.3g})")
        lat = m.lattice
        # Walls act on the wall rows only (render._walls); an interior disk that reached a wall would
        # feel nothing, so such a packing is refused rather than scored wrongly.
        interior = np.setdiff1d(np.arange(n), lat.wall_rows())
        r = lat.diameter / 2
        if interior.size and (np.min(x[interior, 1]) < r or np.max(x[interior, 1]) > lat.ly - r):
            raise SimulationFailed("an interior disk reached a wall during relaxation")
        ref = lat.positions()[:, 0]
        x[:, 0] = ref + (x[:, 0] - ref + lat.lx / 2) % lat.lx - lat.lx / 2
        run = MaterialRun(relaxed=x, fire_iterations=int(lmp.extract_global("ntimestep")),
                          dt=model.timestep(lat), relax_seconds=time.perf_counter() - t0)
        self.lmp.command(f"reset_timestep {self._clock}")
        self._state = (np.array(lmp.numpy.extract_atom("x")[:n]), np.array(lmp.numpy.extract_atom("image")[:n]))
        return run

    def run_case(self, m: Material, model: Model, run: MaterialRun, case_name: str, omega: float,
                 tracked: list[int]) -> CaseRun:
        """One driven case from the relaxed state of the last ``relax`` call."""
        t0 = time.perf_counter()
        lmp = self.lmp
        n = m.n
        x0, image0 = self._state
        lmp.numpy.extract_atom("x")[:n] = x0
        lmp.numpy.extract_atom("image")[:n] = image0
        lmp.numpy.extract_atom("v")[:n] = 0.0
        self._commands(render.case(m, model, case_name, omega, tracked))
        from lammps import LMP_VAR_VECTOR
        names = render.record_variables(tracked)
        cols = ["f_record"] if len(names) == 1 else [f"f_record[{j}]" for j in range(1, len(names) + 1)]
        rows = []
        try:
            # LAMMPS caches a vector variable's value by timestep (even across a delete and a
            # redefinition), so every read must happen on a step no earlier read used: the
            # engine's clock keeps timesteps increasing over the life of the instance.
            for j, col in enumerate(cols, start=1):
                lmp.command(f"variable rec{j} vector {col}")
                rows.append(np.array(lmp.numpy.extract_variable(f"rec{j}", vartype=LMP_VAR_VECTOR), dtype=float))
            self._clock = int(lmp.extract_global("ntimestep")) + 1
            lmp.commands_list(render.case_cleanup(model, tracked, False))
        except Exception as err:
            self.close()
            raise SimulationFailed(_lammps_message(err)) from None
        xs = _unwrap(np.vstack(rows), m.lattice.lx)
        if xs.shape[1] != model.steps:
            raise SimulationFailed(f"recorded {xs.shape[1]} samples, expected {model.steps}")
        if not np.all(np.isfinite(xs)):
            raise SimulationFailed("non-finite positions in the driven run")
        base = run.relaxed[tracked, 0][:, None]
        xs = base + (xs - base + m.lattice.lx / 2) % m.lattice.lx - m.lattice.lx / 2
        if np.max(np.abs(xs - base)) > m.lattice.diameter:
            raise SimulationFailed("a tracked disk moved more than a diameter (unstable run)")
        return CaseRun(case_name, omega, list(tracked), xs, time.perf_counter() - t0)

    def run_material(self, m: Material, model: Model, omegas: list[float],
                     tracked: list[int] | None = None, cases=CASES) -> MaterialRun:
        tracked = [m.output_index] if tracked is None else list(tracked)
        run = self.relax(m, model)
        for w in omegas:
            for c in cases:
                run.cases[(w, c)] = self.run_case(m, model, run, c, w, tracked)
        return run


_ENGINE: LammpsEngine | None = None


def shared_engine() -> LammpsEngine:
    """The process's one LAMMPS engine (created on first use)."""
    global _ENGINE
    if _ENGINE is None:
        _ENGINE = LammpsEngine()
    return _ENGINE
