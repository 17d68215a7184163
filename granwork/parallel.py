"""Where evaluations run: serially, in local processes or on MPI ranks, behind one ``map``.

The evaluated function, ``evaluate_task``, lives at module level so it pickles; a task carries a
material *dictionary*, the model's settings, the frequencies and an engine *name*, never an object
holding an engine. Each process (a pool worker or an MPI rank) makes its own engine on first use
(LAMMPS on ``MPI.COMM_SELF``) and keeps it. Every runner returns results in submission order, so
a run does not depend on where its evaluations ran.
"""
from __future__ import annotations

import os
import signal
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

_ENGINES: dict = {}


def _engine(name: str):
    if name not in _ENGINES:
        from .evaluate import make_engine
        _ENGINES[name] = make_engine(name)
    return _ENGINES[name]


@dataclass(frozen=True)
class Task:
    material: dict  # Material.to_dict() plus rows/cols
    model: dict  # Model.to_dict()
    omegas: tuple[float, ...]
    engine: str  # "lammps" | "linear"


def evaluate_task(task: Task, engine=None) -> dict:
    """One material at every frequency of the task: a JSON-able result, never an exception.

    ``{"status": "ok"|"failed", "reason", "gains": {omega: [4]} or None, "seconds", "engine"}``
    """
    from .evaluate import evaluate
    from .material import from_dict
    from .model import Model
    eng = engine if engine is not None else _engine(task.engine)
    m = from_dict(task.material)
    ev = evaluate(m, Model(**task.model), list(task.omegas), engine=eng)
    name = getattr(ev, "engine", None) or getattr(eng, "name", task.engine)
    return {"status": ev.status, "reason": ev.reason,
            "gains": {w: [float(v) for v in g] for w, g in ev.gains.items()} if ev.ok else None,
            "seconds": float(ev.seconds), "engine": str(name)}


def _ignore_sigint() -> None:
    # Ctrl-C is the master's to handle (checkpoint and exit); a worker finishes its task quietly.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class SerialRunner:
    """Evaluations in this process; an engine object can be handed in (otherwise one per name)."""
    kind = "serial"
    workers = 1

    def __init__(self, engine=None):
        self.engine = engine

    def map(self, tasks):
        return [evaluate_task(t, self.engine) for t in tasks]

    def close(self, cancel: bool = False):
        pass


class PoolRunner:
    """``--workers N``: N local processes (spawned, so no MPI or LAMMPS state is inherited)."""
    kind = "processes"

    def __init__(self, workers: int):
        import multiprocessing as mp
        self.workers = workers
        self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                         initializer=_ignore_sigint)

    def map(self, tasks):
        return list(self._pool.map(evaluate_task, tasks, chunksize=1))

    def close(self, cancel: bool = False):
        self._pool.shutdown(wait=True, cancel_futures=cancel)


class ExecutorRunner:
    """Any ``concurrent.futures`` executor (an ``MPICommExecutor`` under mpiexec)."""

    def __init__(self, executor, workers: int, kind: str = "mpi"):
        self._ex = executor
        self.workers = workers
        self.kind = kind

    def map(self, tasks):
        return list(self._ex.map(evaluate_task, tasks))

    def close(self, cancel: bool = False):
        pass  # the executor's context manager shuts it down


_MPI_ENV = ("PMI_SIZE", "PMI_RANK", "OMPI_COMM_WORLD_SIZE", "MPI_LOCALNRANKS", "PMIX_RANK", "MV2_COMM_WORLD_SIZE")


def mpi_world_size() -> int:
    """Size of MPI_COMM_WORLD when launched by mpiexec/srun, else 1 (mpi4py not even imported)."""
    if not any(k in os.environ for k in _MPI_ENV):
        return 1
    from mpi4py import MPI
    return MPI.COMM_WORLD.Get_size()
