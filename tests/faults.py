"""Test-only launcher: ``python tests/faults.py evolve ...`` is ``granwork evolve ...`` with faults
injected where the crash tests need them. Production code reads no fault setting; this file
installs them through the seams granwork offers (``RunFolder(on_event=...)``) or by wrapping
``granwork.evolution.parallel.evaluate_task``, then calls ``granwork.cli.main``.

``GRANWORK_FAULT_EVOLVE="point@generation[:ACTION]"[,...]``: at that event of writing the run
(``granwork.evolution.runstore.EVENTS``: evaluating, journal, h5, checkpoint, rebuild) the master kills
itself with SIGKILL, or with ACTION ``sleep=S`` sleeps S seconds, or with ``wait=FILE`` waits
until FILE exists (at most 120 s). ``probe=enospc``: the writability probe fails as on a full disk.

``GRANWORK_FAULT_H5_BATCH="ROWS[:SECONDS]"``: run.h5 appended when ROWS rows wait (or SECONDS after
the last append; default never), instead of ``granwork.evolution.loop.H5_BATCH_ROWS`` /
``H5_BATCH_SECONDS``, so that a test knows which generations one append holds (1: every generation).

``GRANWORK_FAULT_WORKER="exit@N[:rank=R][:once=FILE]"``: a worker process (an MPI rank other than
0, or a pool process; with ``rank=R`` only MPI rank R) dies with ``os._exit(3)`` as it starts its
N-th task; with ``once=FILE`` only the first one to get there (FILE marks it).

The hooks are installed when this file is imported, so the pool's spawned workers (which import
it as ``__mp_main__``) and every MPI rank (each runs it) have them too.
"""
import errno
import multiprocessing
import os
import signal
import sys
import time

import granwork.commands.evolve as evolve_command
import granwork.evolution.parallel as parallel
from granwork import cli
from granwork.evolution import runstore

EVOLVE_ENV = "GRANWORK_FAULT_EVOLVE"
H5_BATCH_ENV = "GRANWORK_FAULT_H5_BATCH"
WORKER_ENV = "GRANWORK_FAULT_WORKER"


def _wait_for(path: str) -> None:
    deadline = time.time() + 120
    while not os.path.exists(path) and time.time() < deadline:
        time.sleep(0.02)


def on_event(point: str, generation: int) -> None:
    spec = os.environ.get(EVOLVE_ENV, "")
    if point == "probe" and "probe=enospc" in spec:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    for item in spec.split(","):
        where, _, action = item.partition(":")
        p, _, g = where.partition("@")
        if p == point and g.isdigit() and int(g) == generation:
            if action.startswith("sleep="):
                time.sleep(float(action[6:]))
            elif action.startswith("wait="):
                _wait_for(action[5:])
            else:
                os.kill(os.getpid(), signal.SIGKILL)


class FaultyRunFolder(runstore.RunFolder):
    def __init__(self, path, on_event_=None):
        super().__init__(path, on_event_ or on_event)


_real_evaluate_task = parallel.evaluate_task
_tasks_done = 0


def _worker_dies_here() -> bool:
    global _tasks_done
    spec = os.environ.get(WORKER_ENV)
    if not spec:
        return False
    _tasks_done += 1
    what, _, opts = spec.partition(":")
    action, _, n = what.partition("@")
    if action != "exit" or not n.isdigit() or _tasks_done != int(n):
        return False
    rank = None
    if "mpi4py.MPI" in sys.modules:
        rank = sys.modules["mpi4py.MPI"].COMM_WORLD.Get_rank()
    want = once = None
    for opt in opts.split(":"):
        if opt.startswith("rank="):
            want = opt[5:]
        elif opt.startswith("once="):
            once = opt[5:]
    worker = (rank is not None and rank > 0 and (want is None or str(rank) == want)) or \
             (rank is None and want is None and multiprocessing.parent_process() is not None)
    if not worker:
        return False
    if once is not None:  # only the first process to get here dies (its marker file says so)
        try:
            os.close(os.open(once, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            return False
    return True


def evaluate_task(task, engine=None, material=None, model=None):
    if _worker_dies_here():
        os._exit(3)
    return _real_evaluate_task(task, engine, material, model)


evolve_command.RunFolder = FaultyRunFolder
if os.environ.get(H5_BATCH_ENV):
    import granwork.evolution.loop as loop
    rows, _, seconds = os.environ[H5_BATCH_ENV].partition(":")
    loop.H5_BATCH_ROWS, loop.H5_BATCH_SECONDS = int(rows), float(seconds or "inf")
# the runners look evaluate_task up in granwork.evolution.parallel when they map; the pickled reference
# (__main__.evaluate_task) resolves to this file in pool workers and MPI ranks
parallel.evaluate_task = evaluate_task

if __name__ == "__main__":
    sys.exit(cli.main(sys.argv[1:]))
