"""Where evaluations run: serially, in local processes or on MPI ranks, behind one ``map``.

The evaluated function, ``evaluate_task``, lives at module level so it pickles; a task carries a
material *dictionary*, the model's settings, the frequencies and an engine *name*, never an object
holding an engine. Each process (a pool worker or an MPI rank) makes its own engine on first use
(LAMMPS on ``MPI.COMM_SELF``) and keeps it. Every runner returns results in submission order, so
a run does not depend on where its evaluations ran.
"""
from __future__ import annotations

import functools
import math
import os
import signal
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from itertools import chain

_ENGINES: dict = {}
TIMEOUT_ENV = "GRANWORK_TASK_TIMEOUT"


class WorkerLost(RuntimeError):
    """Evaluations that never came back: a worker died. The last checkpoint is intact."""


def task_timeout() -> float:
    """Seconds one evaluation may take before the master gives up on its worker (default 1 h)."""
    try:
        v = float(os.environ.get(TIMEOUT_ENV, "3600"))
    except ValueError:
        return 3600.0
    return v if v > 0 and v == v else 3600.0


def _engine(name: str):
    if name not in _ENGINES:
        from granwork.evaluation import make_engine
        _ENGINES[name] = make_engine(name)
    return _ENGINES[name]


def material_dict(m) -> dict:
    """A task's material dictionary: ``m.to_dict()`` plus rows and cols (in that order)."""
    d = m.to_dict()  # a new dict: rows and cols set in place, as ``|`` orders them
    d["rows"], d["cols"] = m.rows, m.cols
    return d


@dataclass(frozen=True)
class Task:
    material: dict | None  # Material.to_dict() plus rows/cols (``material_dict``); None: made from ``built``
    model: dict  # Model.to_dict()
    omegas: tuple[float, ...]
    engine: str  # "lammps" | "linear"
    # the Material the master already holds (the loop's own, valid), so a serial run does not
    # validate it again from the dictionary (35 us, 5% of a linear evaluation) nor make the
    # dictionary at all (the loop passes ``material`` None); not sent to other processes, which
    # get the dictionary (made here if need be) and make the Material from it
    built: object = field(default=None, compare=False, repr=False)

    def material_dict(self) -> dict:
        """``material``, or the dictionary of ``built`` where the task was made without it."""
        return self.material if self.material is not None else material_dict(self.built)

    def __getstate__(self) -> dict:
        state = {k: v for k, v in self.__dict__.items() if k != "built"}
        state["material"] = self.material_dict()
        return state


@functools.lru_cache(maxsize=1)
def _imports() -> tuple:
    """What ``evaluate_task`` calls, imported on first use (a process that only hands tasks out
    never loads the engines); three imports per evaluation were 3 us of its 300."""
    from numpy import ndarray
    from granwork.evaluation import evaluate
    from granwork.system.material import from_dict
    from granwork.system.model import Model
    return evaluate, from_dict, Model, ndarray


def evaluate_task(task: Task, engine=None, material=None, model=None) -> dict:
    """One material at every frequency of the task: a JSON-able result, never an exception.

    ``{"status": "ok"|"failed", "reason", "gains": {omega: [4]} or None, "seconds", "engine"}``
    A simulation failure (``SimulationFailed``) is a failed result with its reason; so is any other
    error a material provokes (a bug), with the exception's type, so one bad material never stops
    a run (the run records it; the batch goes on). ``material`` and ``model``: the task's, already
    made from its dictionaries by the caller (``evaluate_tasks``).
    """
    evaluate, from_dict, Model, ndarray = _imports()
    t0 = time.perf_counter()
    try:
        eng = engine if engine is not None else _engine(task.engine)
        m = material if material is not None else task.built if task.built is not None else from_dict(task.material_dict())
        ev = evaluate(m, Model(**task.model) if model is None else model, list(task.omegas), engine=eng)
        name = getattr(ev, "engine", None) or getattr(eng, "name", task.engine)
        gains = None
        if ev.ok:
            # a float64 vector's tolist is its float() values, at a tenth of the cost
            gains = {w: g.tolist() if type(g) is ndarray and g.dtype.char == "d" and g.ndim == 1
                     else [float(v) for v in g] for w, g in ev.gains.items()}
            if not all(map(math.isfinite, chain.from_iterable(gains.values()))):
                return {"status": "failed", "reason": "non-finite gain", "gains": None,
                        "seconds": float(ev.seconds), "engine": str(name)}
        estimate = getattr(ev, "error_estimate", None)
        worst = max(estimate.values()) if ev.ok and estimate else None
        return {"status": ev.status, "reason": ev.reason, "gains": gains,
                "seconds": float(ev.seconds), "engine": str(name),
                "error_estimate": None if worst is None else float(worst)}
    except Exception as err:  # noqa: BLE001 - a material must not stop the run
        _ENGINES.pop(task.engine, None) if engine is None else None  # a fresh engine for the next task
        msg = " ".join(str(err).split())[:300]
        return {"status": "failed", "reason": f"internal error ({type(err).__name__}: {msg})", "gains": None,
                "seconds": time.perf_counter() - t0, "engine": task.engine}


def evaluate_tasks(tasks, engine=None) -> list[dict]:
    """``evaluate_task`` over ``tasks``, the linear engine's relaxations done together first
    (``LinearEngine.prefetch``: bit for bit what each gets alone, so how tasks are grouped never
    changes a result)."""
    from granwork.system.material import from_dict
    from granwork.system.model import Model
    try:  # made once here for the prefetch and the evaluations alike
        mats = [from_dict(t.material) if t.built is None else t.built for t in tasks]
        made: dict = {}  # a batch shares one model dict (loop._run_tasks): one Model per dict
        models = []
        for t in tasks:
            model = made.get(id(t.model))
            if model is None:  # (setdefault would build a Model for every task: 5 us each)
                model = made[id(t.model)] = Model(**t.model)
            models.append(model)
    except Exception:  # noqa: BLE001 - a bad task: evaluate_task reports it as failed, one by one
        return [evaluate_task(t, engine) for t in tasks]
    linear = [(m, model, t.omegas) for t, m, model in zip(tasks, mats, models) if t.engine == "linear"]
    if len(linear) > 1:
        eng = engine if engine is not None else _engine("linear")
        if hasattr(eng, "prefetch"):
            from granwork.linear.engine import prefetch_pairs
            try:
                prefetch_pairs(eng, linear)
            except Exception:  # noqa: BLE001 - only a cache: each task relaxes alone and reports
                pass
    return [evaluate_task(t, engine, m, model) for t, m, model in zip(tasks, mats, models)]


def _ignore_sigint() -> None:
    # Ctrl-C is the master's to handle (checkpoint and exit); a worker finishes its task quietly.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # what every task needs, imported while the master starts the run (spawned workers begin empty)
    import granwork.evaluation  # noqa: F401


class SerialRunner:
    """Evaluations in this process; an engine object can be handed in (otherwise one per name)."""
    kind = "serial"
    workers = 1

    def __init__(self, engine=None):
        self.engine = engine

    def map(self, tasks):
        return evaluate_tasks(tasks, self.engine)

    def close(self, cancel: bool = False):
        pass


class PoolRunner:
    """``--workers N``: N local processes (spawned, so no MPI or LAMMPS state is inherited)."""
    kind = "processes"

    RETRIES = 2

    def __init__(self, workers: int):
        self.workers = workers
        self.restarts = 0
        self._pool = self._new_pool()

    def _new_pool(self):
        import multiprocessing as mp
        return ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context("spawn"),
                                   initializer=_ignore_sigint)

    def map(self, tasks):
        """Results in order. A worker process that dies (killed, out of memory) breaks the pool:
        the pool is made again and the whole batch run again (evaluations are deterministic, so
        this changes nothing), at most ``RETRIES`` times per batch; then ``WorkerLost``."""
        for attempt in range(self.RETRIES + 1):
            try:
                return self._map(tasks)
            except BrokenProcessPool:
                # waited for: a broken pool's manager thread still closing its wakeup pipe when the
                # interpreter exits races concurrent.futures' exit hook, which writes to that pipe
                # unlocked (CPython 3.11: "Exception ignored ... OSError: Bad file descriptor" on
                # stderr after WorkerLost; once in this test suite's runs under load). Its workers
                # are dead or terminated by then, so the wait is short.
                self._pool.shutdown(wait=True, cancel_futures=True)
                self._pool = self._new_pool()
                self.restarts += 1
        raise WorkerLost(f"worker processes died {self.RETRIES + 1} times in one batch of evaluations")

    def _map(self, tasks):
        """The batch in chunks (one MD task each; linear tasks, whose evaluation costs about a
        millisecond, several per chunk so the transfer is amortised). Each worker is kept two chunks
        ahead, taken from the front; while chunks are left, the master, instead of waiting,
        evaluates one from the back, then tops the workers up again. So the master's core is not
        idle, and it covers the workers' start-up (a spawned worker imports granwork and starts
        LAMMPS before its first result). Futures are never cancelled: a pool that breaks would
        then trip over them (concurrent.futures' InvalidStateError)."""
        from collections import deque
        from concurrent.futures import FIRST_COMPLETED, wait
        size = 1
        if tasks and all(t.engine == "linear" for t in tasks):
            size = max(1, -(-len(tasks) // (4 * (self.workers + 1))))
        chunks = [tasks[i:i + size] for i in range(0, len(tasks), size)]
        out: list = [None] * len(chunks)
        todo = deque(range(len(chunks)))
        running: dict = {}

        def collect(futures):
            for f in futures:
                out[running.pop(f)] = f.result()

        while todo or running:
            while todo and len(running) < 2 * self.workers:
                i = todo.popleft()
                running[self._pool.submit(evaluate_tasks, chunks[i])] = i
            if todo:
                i = todo.pop()
                out[i] = evaluate_tasks(chunks[i])
                collect([f for f in running if f.done()])
            else:
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                collect(done)
        return [r for chunk in out for r in chunk]

    def close(self, cancel: bool = False):
        self._pool.shutdown(wait=True, cancel_futures=cancel)


class ExecutorRunner:
    """Any ``concurrent.futures`` executor (an ``MPICommExecutor`` under mpiexec)."""

    def __init__(self, executor, workers: int, kind: str = "mpi"):
        self._ex = executor
        self.workers = workers
        self.kind = kind

    def map(self, tasks):
        """Results in order, or ``WorkerLost`` when they do not all come within the timeout
        (a worker rank that died without mpiexec ending the job: the master never waits forever)."""
        from concurrent.futures import TimeoutError as FuturesTimeout
        per = task_timeout()
        timeout = per * -(-len(tasks) // max(1, self.workers)) + min(60.0, per)
        try:
            return list(self._ex.map(evaluate_task, tasks, timeout=timeout))
        except FuturesTimeout:
            raise WorkerLost(f"no results from the {self.workers} worker ranks within {timeout:.0f} s "
                             f"({TIMEOUT_ENV} = {task_timeout():g} s per evaluation)") from None

    def close(self, cancel: bool = False):
        pass  # the executor's context manager shuts it down


_MPI_ENV = ("PMI_SIZE", "PMI_RANK", "OMPI_COMM_WORLD_SIZE", "MPI_LOCALNRANKS", "PMIX_RANK", "MV2_COMM_WORLD_SIZE")


def launched_by_mpi() -> bool:
    """Whether this process was started by mpiexec/srun (its environment says so)."""
    return any(k in os.environ for k in _MPI_ENV)


def mpi_world_size() -> int:
    """Size of MPI_COMM_WORLD when launched by mpiexec/srun, else 1 (mpi4py not even imported)."""
    if not launched_by_mpi():
        return 1
    from mpi4py import MPI
    return MPI.COMM_WORLD.Get_size()


@dataclass
class RankGroups:
    """``MPI.COMM_WORLD`` split into groups of K consecutive ranks, one LAMMPS instance each."""
    world: object  # MPI.COMM_WORLD
    comm: object  # this rank's group
    index: int  # this rank's group
    count: int  # groups

    @property
    def leader(self) -> bool:
        """Rank 0 of its group: the one that keeps (and, for world rank 0, reports) results."""
        return self.comm.Get_rank() == 0

    def engine(self, name: str):
        """The engine a task names: LAMMPS on the group, the linear engine (serial) per rank."""
        if name != "lammps":
            return _engine(name)
        if "lammps@group" not in _ENGINES:
            from granwork.md.engine import LammpsEngine
            _ENGINES["lammps@group"] = LammpsEngine(self.comm)
        return _ENGINES["lammps@group"]


def split_world(ranks_per_evaluation: int) -> RankGroups:
    """Groups of ``ranks_per_evaluation`` ranks; the count must divide the world's size."""
    from mpi4py import MPI
    from granwork.errors import InputError
    world = MPI.COMM_WORLD
    size, k = world.Get_size(), int(ranks_per_evaluation)
    if k < 1 or size % k:
        raise InputError("--ranks-per-evaluation", f"must divide the number of MPI ranks ({size}), got {k}")
    color = world.Get_rank() // k
    return RankGroups(world, world.Split(color, world.Get_rank()), color, size // k)


def group_map(groups: RankGroups, items, evaluate_one) -> list:
    """``evaluate_one(item, groups)`` for every item, item j on group j % count (every rank of the
    group makes the call); on world rank 0 the leaders' results in item order, elsewhere None."""
    mine = {j: evaluate_one(item, groups) for j, item in enumerate(items) if j % groups.count == groups.index}
    sent = mine if groups.leader else {}
    parts = groups.world.gather(sent, root=0)
    if parts is None:
        return None
    merged = {j: r for part in parts for j, r in part.items()}
    return [merged[j] for j in range(len(items))]


def _group_task(task: Task, groups: RankGroups) -> dict:
    return evaluate_task(task, groups.engine(task.engine))


class GroupRunner:
    """``--ranks-per-evaluation K`` under mpiexec: world rank 0 (the master, leader of group 0)
    hands every rank the generation's tasks, each group of K ranks evaluates its share with one
    LAMMPS instance on the group's communicator (LAMMPS's own domain decomposition), and the
    group leaders' results come back to rank 0 in submission order. The master's group evaluates
    too, so no rank idles; the other ranks run ``serve`` until ``close``."""
    kind = "mpi-groups"

    def __init__(self, groups: RankGroups):
        self.groups = groups
        self.workers = groups.count
        self.ranks_per_evaluation = groups.comm.Get_size()
        self._closed = False

    def map(self, tasks):
        tasks = self.groups.world.bcast(list(tasks), root=0)
        return group_map(self.groups, tasks, _group_task)

    def close(self, cancel: bool = False):
        if not self._closed:
            self._closed = True
            self.groups.world.bcast(None, root=0)


def serve(groups: RankGroups) -> None:
    """A rank other than world rank 0: evaluate each batch rank 0 sends, until it sends None."""
    while True:
        tasks = groups.world.bcast(None, root=0)
        if tasks is None:
            return
        group_map(groups, tasks, _group_task)
