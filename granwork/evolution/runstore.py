"""A run's folder on disk: crash-safe checkpoint and journal, the run.h5 results file, the log.

``runs/NAME/``::

    run.h5           results (layout below), appended after every generation, or every few
                     where generations are quick (granwork.evolution.loop.H5_BATCH_SECONDS)
    checkpoint.json  the state to continue from: population, RNG state, counters, journal length
    journal.jsonl    one JSON line per generation with every candidate (the source of run.h5 and
                     of the evaluation cache); only its first ``journal_bytes`` bytes are valid
    evolve.log       human-readable log, one line per generation
    .lock            while a process writes the run: flocked by it, holding its pid and host
                     (one writer per folder; a second ``evolve`` into it is refused)

Crash safety. Per generation the master (1) appends the generation's line to the journal and
fsyncs it, (2) appends the generation to run.h5 (or keeps its rows for the next append: a kill
may leave run.h5 a few generations behind the checkpoint), (3) replaces checkpoint.json atomically
(temporary file, fsync, ``os.replace``, fsync of the folder); the evolution loop does the fsyncs
of (1) and all of (3) in a thread (``Durability``) while it goes on with the next generation. A kill at any moment leaves a
checkpoint that is complete and names a journal prefix that is complete; ``--resume`` truncates
the journal to that prefix and rebuilds run.h5 from it (into a temporary file, renamed), so a
half-written journal line or a half-appended run.h5 never survives. Nothing is pickled.

run.h5 layout (H5MD-like: a creator header, parameters, per-step observables with ``step``)::

    /h5md                       attrs version = [1, 1]; /h5md/creator attrs name, version
    /parameters                 attrs: experiment (JSON: the settings that determine the run),
                                execution (JSON: workers, runner, folder), model (JSON),
                                objectives (labels, e.g. ["nand@10", "nand@20"]), seed,
                                granwork_version, lammps_version
    /individuals/               one row per candidate per generation (the population before
                                selection: survivors, offspring and the newcomer), generation-major
        generation [M] int32    id [M] int64    parent [M] int64 (-1: random)   clade [M] int64
        age [M] int32           selected [M] u1 (survived selection)   rank [M] int32 (front on
        age + objectives)       pareto [M] u1 (selected and non-dominated on the objectives)
        evaluated [M] u1 (simulated in this generation; 0: carried over or found in the cache)
        failed [M] u1           engine [M] str (what scored it: lammps | linear)
        stiffness [M, n] f8     input1, input2, output [M] int32    omega, phase [M] f8 (NaN:
        not evolved)            objectives [M, k] f8 (1e9 for a failure)
        gains [M, k, 4] f8      (the gains objective j was computed from, case order 00 01 10 11)
    /generations/               step [G] int32, offset [G] int64, count [G] int64: the rows of
                                generation step[i] are individuals[offset[i]:offset[i]+count[i]]
    /observables/<name>/        step [G], value: best_objectives [G, k] and mean_objectives
                                [G, k] over the selected population (mean over non-failed, non-refused),
                                evaluations, failures, cache_hits [G] (cumulative counts)
    /timing/                    generation_seconds [G], seconds [M] (wall clock, not reproducible)

Generation 0 is the random initial population; G = generations done + 1.
"""
from __future__ import annotations

import errno
import json
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from granwork.measure.score import WORST

CHECKPOINT = "checkpoint.json"
JOURNAL = "journal.jsonl"
RESULTS = "run.h5"
LOG = "evolve.log"
FORMAT = "granwork.evolution.checkpoint"
FORMAT_VERSION = 1
LOCK = ".lock"


# --- events --------------------------------------------------------------------------------

def no_event(point: str, generation: int) -> None:
    """The default ``on_event``: nothing happens."""


# ``on_event(point, generation)`` is called at these moments of writing a run, so that a test can
# stop the process exactly there (tests/faults.py kills it; production passes nothing):
EVENTS = {
    "evaluating": "between two evaluations (before a batch is handed to the runner)",
    "journal": "half of the generation's journal line written",
    "h5": "inside the run.h5 append (the id column written)",
    "checkpoint": "temporary checkpoint written, not yet renamed",
    "rebuild": "--resume rebuilding run.h5, generation g in the temporary file",
    "probe": "the writability probe file opened, nothing written (generation -1); an OSError "
             "raised here is the probe's",
}


# --- atomic files -----------------------------------------------------------------------------

def fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_atomic(path: Path, data: bytes, generation: int = -1, on_event=no_event) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    on_event("checkpoint", generation)
    os.replace(tmp, path)
    fsync_dir(path.parent)


def _json_default(v):
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not JSON-able: {type(v).__name__}")


# one encoder for every call: json.dumps with options builds a new one each time, which costs
# more than encoding a material (the journal and checkpoint encode thousands per generation)
_ENCODER = json.JSONEncoder(default=_json_default, allow_nan=False, separators=(",", ":"))


def dumps(obj) -> str:
    return _ENCODER.encode(obj)


class ResumeError(ValueError):
    """A run folder that cannot be resumed; the message says why."""


PROBE_BYTES = 1 << 20  # a run's first generation needs more than this


def probe_write(folder: Path, on_event=no_event) -> str | None:
    """Why ``folder`` cannot take a run (None: it can): a probe file of ``PROBE_BYTES`` is written,
    fsynced and removed, so a read-only or full file system is found before any computing
    (``os.access`` says yes to root on read-only file systems, and an empty file fits on a full one)."""
    name = None
    try:
        fd, name = tempfile.mkstemp(prefix=".granwork-probe-", dir=folder)
        with os.fdopen(fd, "wb") as f:
            on_event("probe", -1)
            f.write(b"\0" * PROBE_BYTES)
            f.flush()
            os.fsync(f.fileno())
    except OSError as err:
        if err.errno == errno.ENOSPC:
            return f"{folder} is full (No space left on device: a run needs at least {PROBE_BYTES >> 20} MB free)"
        return f"{folder} is not writable ({err.strerror})"
    finally:
        if name is not None:
            try:
                os.unlink(name)
            except OSError:
                pass
    return None


# --- the folder -------------------------------------------------------------------------------

class RunLocked(Exception):
    """Another live process writes the run folder; ``holder`` is what its lock file says."""

    def __init__(self, path: Path, holder: dict):
        self.path = path
        self.holder = holder
        if holder.get("pid"):
            who = f"process {holder['pid']} on {holder.get('host', '?')}"
            since = f"since {holder['since']}; " if holder.get("since") else ""
        else:  # it has the lock but has not written its name yet (or wrote something else)
            who, since = "another process", ""
        super().__init__(f"is being written by {who} ({since}wait for it to end, or stop it and then "
                         f"granwork evolve --resume {path})")


def _read_holder(fd: int) -> dict:
    # the holder writes its name just after taking the lock: an empty file may be that moment
    for _ in range(20):
        raw = os.pread(fd, 4096, 0)
        if raw:
            try:
                d = json.loads(raw.decode("utf-8"))
                return d if isinstance(d, dict) else {}
            except (UnicodeDecodeError, ValueError):
                return {}
        time.sleep(0.01)
    return {}


class RunFolder:
    """A run's folder. ``on_event(point, generation)`` is called at the moments listed in
    ``EVENTS`` (crash tests only; the default does nothing)."""

    def __init__(self, path: str | Path, on_event=None):
        self.path = Path(path)
        self.on_event = on_event or no_event
        self._lock_fd: int | None = None

    @property
    def lock_path(self) -> Path:
        return self.path / LOCK

    @property
    def locked(self) -> bool:
        """This process holds the folder's lock."""
        return self._lock_fd is not None

    def lock(self) -> None:
        """Become the folder's one writer: an exclusive ``flock`` on ``RUN/.lock``, which then
        holds this process's pid and host; ``RunLocked`` (naming the holder) if another process
        has it. The folder must exist. The kernel drops a flock when its process dies, so a run
        killed with SIGKILL never blocks its ``--resume``."""
        import fcntl
        import socket
        while True:
            fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_holder(fd)
                os.close(fd)
                raise RunLocked(self.path, holder) from None
            except BaseException:
                os.close(fd)
                raise
            # the holder before us may have removed the file between our open and our flock
            # (``unlock``): a lock on a removed file locks nothing, so take the new one
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.lock_path))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        holder = {"pid": os.getpid(), "host": socket.gethostname(),
                  "since": time.strftime("%Y-%m-%d %H:%M:%S")}
        data = (dumps(holder) + "\n").encode()
        os.ftruncate(fd, 0)
        os.pwrite(fd, data, 0)
        self._lock_fd = fd

    def unlock(self) -> None:
        """Give the lock up and remove its file (removed while still locked, so that a process
        waiting on the old file sees that it is gone and takes a new one)."""
        if self._lock_fd is None:
            return
        try:
            self.lock_path.unlink()
        except FileNotFoundError:  # the folder was removed (an interrupted start)
            pass
        os.close(self._lock_fd)
        self._lock_fd = None

    @property
    def checkpoint_path(self) -> Path:
        return self.path / CHECKPOINT

    @property
    def journal_path(self) -> Path:
        return self.path / JOURNAL

    @property
    def results_path(self) -> Path:
        return self.path / RESULTS

    @property
    def log_path(self) -> Path:
        return self.path / LOG

    def exists(self) -> bool:
        return self.checkpoint_path.exists()

    def writable_problem(self, ignore: frozenset[str] = frozenset()) -> str | None:
        """Why the run cannot be written here (None: it can); files named in ``ignore`` do not
        make the folder non-empty. Creates nothing."""
        p = self.path.resolve()
        probe = p
        while not probe.exists():
            probe = probe.parent
        if not probe.is_dir():
            return f"{probe} is not a folder"
        problem = probe_write(probe, self.on_event)
        if problem:
            return problem
        if p.exists() and any(q.name not in ignore for q in p.iterdir()):
            return "exists and is not empty (use --resume to continue a run, or another --out)"
        return None

    def create(self) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        probe = self.path / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()

    def check_resumable(self) -> dict:
        """The checkpoint, after checking that it and the journal prefix it names are whole and
        agree; ``ResumeError`` (why not) otherwise. Reads only: a run that cannot be resumed is
        left exactly as it was (``read_journal`` truncates, so it must come after this)."""
        ck = self.checkpoint_path
        try:
            raw = ck.read_bytes()
        except FileNotFoundError:
            raise ResumeError(f"no {CHECKPOINT} here (not a granwork evolve run)") from None
        except OSError as err:
            raise ResumeError(f"{ck} cannot be read ({err.strerror})") from None
        try:
            st = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, ValueError):
            raise ResumeError(f"{ck} is not valid JSON (a damaged checkpoint)") from None
        if not isinstance(st, dict) or st.get("format") != FORMAT:
            raise ResumeError(f"{ck} is not a granwork evolve checkpoint")
        if st.get("version") != FORMAT_VERSION:
            raise ResumeError(f"{ck} has format version {st.get('version')!r}, this granwork reads {FORMAT_VERSION}")
        for key, kind in (("experiment", dict), ("generation", int), ("next_id", int), ("rng", dict),
                          ("counters", dict), ("journal_bytes", int), ("population", list)):
            v = st.get(key)
            if not isinstance(v, kind) or isinstance(v, bool) or (kind is int and v < 0):
                raise ResumeError(f"{ck}: {key} is missing or damaged")
        for key in ("evaluations", "failures", "cache_hits"):
            v = st["counters"].get(key)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise ResumeError(f"{ck}: counters.{key} is missing or damaged")
        for i, p in enumerate(st["population"]):
            if not isinstance(p, dict) or not {"id", "parent", "clade", "age", "material", "result"} <= set(p):
                raise ResumeError(f"{ck}: population[{i}] is damaged")
            r = p["result"]
            if not isinstance(r, dict) or r.get("status") not in ("ok", "failed") or "engine" not in r:
                raise ResumeError(f"{ck}: population[{i}].result is damaged")
        # the journal prefix: whole lines, generations 0 .. generation in order
        jr = self.journal_path
        try:
            size = jr.stat().st_size
        except FileNotFoundError:
            raise ResumeError(f"{jr} is missing (the run's record of every generation)") from None
        n = st["journal_bytes"]
        if size < n:
            raise ResumeError(f"{jr} is shorter ({size} bytes) than the checkpoint says ({n}): it was damaged")
        with open(jr, "rb") as f:
            data = f.read(n)
        if not data.endswith(b"\n"):
            raise ResumeError(f"{jr}: its first {n} bytes do not end a line (damaged)")
        expect = 0
        for lineno, line in enumerate(data.splitlines(), start=1):
            try:
                rec = json.loads(line.decode("utf-8"))
            except (UnicodeDecodeError, ValueError):
                raise ResumeError(f"{jr}: line {lineno} is not valid JSON (damaged)") from None
            if not isinstance(rec, dict) or rec.get("generation") != expect or not isinstance(rec.get("pool"), list):
                raise ResumeError(f"{jr}: line {lineno} is not generation {expect} (damaged)")
            expect += 1
        if expect != st["generation"] + 1:
            raise ResumeError(f"{jr} holds generations 0-{expect - 1}, the checkpoint is at {st['generation']}")
        return st

    # checkpoint
    def read_checkpoint(self) -> dict:
        return json.loads(self.checkpoint_path.read_text())

    def write_checkpoint(self, state: dict) -> None:
        self.write_checkpoint_text(dumps(state), state.get("generation", -1))

    def write_checkpoint_text(self, text: str, generation: int) -> None:
        """``write_checkpoint`` of a state already in JSON (``dumps``)."""
        write_atomic(self.checkpoint_path, text.encode(), generation, self.on_event)

    # journal
    def append_journal(self, record: dict) -> int:
        """Append one generation's line, fsynced; returns the journal's new length in bytes."""
        return self.append_journal_line((dumps(record) + "\n").encode(), record["generation"])

    def append_journal_line(self, line: bytes, generation: int, sync: bool = True) -> int:
        """``append_journal`` of a record already in JSON (``dumps``, newline-terminated);
        ``sync`` False: not fsynced (``sync_journal`` does it, before the checkpoint naming it).
        Written through the descriptor (a file object costs more syscalls and objects than the
        write, every generation)."""
        fd = os.open(self.journal_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        try:
            half = len(line) // 2
            data = memoryview(line)
            _write_all(fd, data[:half])
            self.on_event("journal", generation)
            _write_all(fd, data[half:])
            if sync:
                os.fsync(fd)
            return os.lseek(fd, 0, os.SEEK_CUR)
        finally:
            os.close(fd)

    def sync_journal(self) -> None:
        fd = os.open(self.journal_path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    def read_journal(self, nbytes: int) -> list[dict]:
        """The valid journal prefix; the file is truncated to it (dropping any torn tail)."""
        with open(self.journal_path, "r+b") as f:
            f.truncate(nbytes)
            f.seek(0)
            data = f.read()
            os.fsync(f.fileno())
        return [json.loads(line) for line in data.splitlines() if line.strip()]

    def log(self, text: str) -> None:
        with open(self.log_path, "a") as f:
            f.write(time.strftime("%Y-%m-%d %H:%M:%S ") + text + "\n")


def _write_all(fd: int, data: memoryview) -> None:
    """``os.write`` until all of ``data`` is written (a write may take part of it)."""
    while len(data):
        data = data[os.write(fd, data):]


class Durability:
    """Each generation made durable off the master's thread: the journal fsynced, then the
    checkpoint replaced atomically (``write_atomic``), in a thread, while the master goes on.

    The order on disk is the one the master would make alone (journal line written, then run.h5,
    then the checkpoint naming that journal prefix), and a kill at any moment leaves what a kill
    of the serial writer could leave, so resume is unchanged. The waits on the disk (three
    fsyncs and a rename, 1 to 15 ms a generation here) overlap the next generation's evaluations.
    One job at a time: ``submit`` first waits for the previous one; ``wait`` for the last; an
    error of a job (a full disk) is raised by the next ``submit`` or ``wait``. One thread serves
    the jobs (starting a thread per job costs a scheduling delay, 2-3 ms here); ``close`` ends it.
    """

    def __init__(self, folder: RunFolder):
        import threading
        self.folder = folder
        self._cv = threading.Condition()
        self._job: tuple | None = None  # (checkpoint text, generation) queued or being written
        self._stop = False
        self._thread = None
        self._error: BaseException | None = None

    def submit(self, checkpoint_text: str, generation: int) -> None:
        import threading
        self.wait()
        with self._cv:
            self._job = (checkpoint_text, generation)
            self._cv.notify_all()
        if self._thread is None:
            self._stop = False
            self._thread = threading.Thread(target=self._serve, name="granwork-checkpoint", daemon=True)
            self._thread.start()

    def _serve(self) -> None:
        while True:
            with self._cv:
                while self._job is None and not self._stop:
                    self._cv.wait()
                if self._job is None:
                    return
                text, generation = self._job
            try:
                self.folder.sync_journal()
                self.folder.write_checkpoint_text(text, generation)
            except BaseException as err:  # noqa: BLE001 - handed to the master's thread
                self._error = err
            with self._cv:
                self._job = None
                self._cv.notify_all()

    def wait(self) -> None:
        with self._cv:
            while self._job is not None:
                self._cv.wait()
        if self._error is not None:
            err, self._error = self._error, None
            raise err

    def close(self) -> None:
        """``wait``, then end the thread (a later ``submit`` starts another)."""
        try:
            self.wait()
        finally:
            if self._thread is not None:
                with self._cv:
                    self._stop = True
                    self._cv.notify_all()
                self._thread.join()
                self._thread = None


# --- run.h5 -----------------------------------------------------------------------------------

def _columns(gen: dict, k: int, n: int) -> dict[str, np.ndarray]:
    pool = gen["pool"]
    m = len(pool)
    cols = {
        "generation": np.full(m, gen["generation"], dtype=np.int32),
        "id": np.array([r["id"] for r in pool], dtype=np.int64),
        "parent": np.array([r["parent"] for r in pool], dtype=np.int64),
        "clade": np.array([r["clade"] for r in pool], dtype=np.int64),
        "age": np.array([r["age"] for r in pool], dtype=np.int32),
        "selected": np.array([r["selected"] for r in pool], dtype=np.uint8),
        "rank": np.array([r["rank"] for r in pool], dtype=np.int32),
        "pareto": np.array([r["pareto"] for r in pool], dtype=np.uint8),
        "evaluated": np.array([r["evaluated"] for r in pool], dtype=np.uint8),
        "failed": np.array([r["status"] != "ok" for r in pool], dtype=np.uint8),
        "engine": np.array([r["engine"] for r in pool], dtype=object),
        "stiffness": np.array([r["material"]["stiffness"] for r in pool], dtype=float).reshape(m, n),
        "input1": np.array([r["material"]["input1"] for r in pool], dtype=np.int32),
        "input2": np.array([r["material"]["input2"] for r in pool], dtype=np.int32),
        "output": np.array([r["output"] for r in pool], dtype=np.int32),
        # dtype=float turns None (not evolved; a failure's gains) into NaN without a Python call per number
        "omega": np.array([r["material"].get("omega") for r in pool], dtype=float).reshape(m),
        "phase": np.array([r["material"].get("phase") for r in pool], dtype=float).reshape(m),
        "objectives": np.array([r["objectives"] for r in pool], dtype=float).reshape(m, k),
        "gains": np.array([r["gains"] for r in pool], dtype=float).reshape(m, k, 4),
        # the evaluation's own estimate of its worst gain error (granwork.measure.errors); NaN: none
        "error_estimate": np.array([r.get("error_estimate") for r in pool], dtype=float).reshape(m),
    }
    return cols


# A generation's append to a compressed column re-reads, inflates and deflates the chunk it ends in:
# at population 50 the three 2-D columns (stiffness, objectives, gains) cost 2-3 ms a generation,
# a fifth of the master's time (measured with granwork bench loop). Small runs are small files
# (population 50, 500 generations: about 15 MB uncompressed), so only columns created with at least
# this many rows (population 1,000 and up, or a rebuild's many generations) are compressed.
COMPRESS_ROWS = 1000
# Of those, the columns that compress: stiffness (on the 0.1 grid, or a parent's values) and the
# rounded objectives. The gains are float noise to gzip (a 1.5% smaller file for a third of the
# append's time) and the byte shuffle made the file larger here. Population 2,000, 10 generations
# (synthetic gains): stiffness, gains, objectives with shuffle 37 ms a generation, 11.1 MB;
# stiffness and objectives without 13-16 ms, 9.9-10.4 MB; nothing compressed 11 ms, 18.4 MB.
COMPRESSED = ("stiffness", "objectives")


def _append(group, name: str, values: np.ndarray) -> int:
    import h5py
    bname = name.encode()
    try:
        dsid = h5py.h5d.open(group.id, bname)
    except KeyError:
        kwargs = {}
        if values.dtype == object:
            kwargs["dtype"] = h5py.string_dtype()
        if values.ndim > 1 and len(values) >= COMPRESS_ROWS and name in COMPRESSED:
            # level 1: at population 2000 the default level (4) costs 40 ms a generation, level 1
            # 3 times less, for a file 3% larger (measured; readers see no difference)
            kwargs.update(compression="gzip", compression_opts=1)
        chunk = (max(256, len(values)),) + values.shape[1:]
        group.create_dataset(name, data=values, maxshape=(None,) + values.shape[1:], chunks=chunk, **kwargs)
        return 0
    # through the low-level API: h5py's high-level lookups and slicing cost more than the write
    # itself for a generation's rows (run.h5 has ~45 datasets)
    shape = dsid.shape
    start = shape[0]
    dsid.set_extent((start + len(values),) + shape[1:])
    if values.dtype == object:  # strings (the engine column), as h5py's own slicing writes them
        data = np.asarray(values, dtype=h5py.string_dtype())
        mtype = h5py.h5t.py_create(data.dtype)
    else:
        data, mtype = np.ascontiguousarray(values, dtype=dsid.dtype), None
    file_space = dsid.get_space()
    file_space.select_hyperslab((start,) + (0,) * (data.ndim - 1), data.shape)
    dsid.write(h5py.h5s.create_simple(data.shape), file_space, data, mtype=mtype)
    return start


def generation_stats(gen: dict, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Best and mean of every objective over the selected population (mean over the members
    neither failed nor refused)."""
    sel = [r for r in gen["pool"] if r["selected"]]
    objs = np.array([r["objectives"] for r in sel], dtype=float).reshape(len(sel), k)
    ok = np.array([r["status"] == "ok" for r in sel])
    return _stats(objs, ok, k)


def _stats(objs: np.ndarray, ok: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    best = objs.min(axis=0)
    # a member refused by [selection] max_error_estimate ran (status ok) but carries a failure's
    # objectives: one of them made a population's mean 2e7
    ok = ok & np.all(objs < WORST, axis=1)
    mean = objs[ok].mean(axis=0) if ok.any() else np.full(k, np.nan)
    return best, mean


def init_results(path: Path, header: dict) -> None:
    """A new run.h5 with its header (``header``: attrs for /parameters, JSON-able)."""
    import h5py
    with h5py.File(path, "w") as f:
        h = f.create_group("h5md")
        h.attrs["version"] = np.array([1, 1], dtype=np.int32)
        c = h.create_group("creator")
        c.attrs["name"] = "granwork"
        c.attrs["version"] = header["granwork_version"]
        p = f.create_group("parameters")
        for key, value in header.items():
            if isinstance(value, (dict, list)) and key != "objectives":
                p.attrs[key] = dumps(value)
            elif value is None:
                p.attrs[key] = ""
            else:
                p.attrs[key] = value


def append_results(path: Path, gen: dict, k: int, n: int, on_event=no_event,
                   columns: dict[str, np.ndarray] | None = None, row_seconds: np.ndarray | None = None) -> None:
    """Append one generation (a journal record) to run.h5. ``columns`` and ``row_seconds``: the
    rows already as ``_columns`` and the seconds of ``gen["pool"]`` make them (``gen`` then needs
    no pool)."""
    if columns is None:
        columns = _columns(gen, k, n)
        row_seconds = np.array([r["seconds"] for r in gen["pool"]], dtype=float)
    append_generations(path, [(gen, columns, row_seconds)], k, on_event)


def append_generations(path: Path, items: list[tuple[dict, dict, np.ndarray]], k: int, on_event=no_event) -> None:
    """Append generations to run.h5 in one go, each ``(gen, columns, row_seconds)`` as for
    ``append_results`` with columns (consecutive generations, in order): one write per dataset
    however many generations (the file's cost is mostly per dataset written: ``rebuild_results``
    writes many generations at a time)."""
    import h5py
    if not items:
        return
    steps = np.array([gen["generation"] for gen, _, _ in items], dtype=np.int32)
    counts = np.array([len(cols["id"]) for _, cols, _ in items], dtype=np.int64)
    stats = []
    for _, cols, _ in items:
        sel = cols["selected"] == 1
        stats.append(_stats(cols["objectives"][sel], cols["failed"][sel] == 0, k))
    first = items[0][1]
    if len(items) == 1:
        cols = first
    else:
        cols = {name: np.concatenate([c[name] for _, c, _ in items]) for name in first}
    with h5py.File(path, "a") as f:
        ind = f.require_group("individuals")
        offset = None
        for name, values in cols.items():
            start = _append(ind, name, values)
            offset = start if offset is None else offset
            if name == "id":
                for g in steps.tolist():
                    on_event("h5", g)
        gens = f.require_group("generations")
        _append(gens, "step", steps)
        _append(gens, "offset", offset + np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64))
        _append(gens, "count", counts)
        obs = f.require_group("observables")
        values = [("best_objectives", np.array([b for b, _ in stats]).reshape(len(items), k)),
                  ("mean_objectives", np.array([m for _, m in stats]).reshape(len(items), k))]
        for name in ("evaluations", "failures", "cache_hits", "polish_evaluations"):
            if name in items[0][0]:  # polish_evaluations: memetic runs (memetic.py)
                values.append((name, np.array([gen[name] for gen, _, _ in items], dtype=np.int64)))
        for name, value in values:
            grp = obs.require_group(name)
            _append(grp, "step", steps)
            _append(grp, "value", value)
        t = f.require_group("timing")
        _append(t, "generation_seconds", np.array([gen["seconds"] for gen, _, _ in items], dtype=float))
        _append(t, "seconds", np.concatenate([np.asarray(r, dtype=float) for _, _, r in items]))


REBUILD_ROWS = 20000  # rows of run.h5 rebuilt per write (memory: ~7 MB of columns for 5 x 6 disks)


def rebuild_results(path: Path, header: dict, generations: list[dict], k: int, n: int,
                    on_event=no_event) -> None:
    """run.h5 made again from journal records, into a temporary file that replaces it."""
    tmp = path.with_name(path.name + ".tmp")
    init_results(tmp, header)
    batch, rows = [], 0
    for i, gen in enumerate(generations):
        cols = _columns(gen, k, n)
        batch.append((gen, cols, np.array([r["seconds"] for r in gen["pool"]], dtype=float)))
        rows += len(cols["id"])
        # generation 0 alone (it sizes the datasets' chunks, as in the run), then up to
        # REBUILD_ROWS rows per write
        if i == 0 or rows >= REBUILD_ROWS or i == len(generations) - 1:
            append_generations(tmp, batch, k, on_event)
            for g, _, _ in batch:
                on_event("rebuild", g["generation"])
            batch, rows = [], 0
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fsync_dir(path.parent)


# --- reading a run ----------------------------------------------------------------------------

class Run:
    """run.h5 read into memory (a finished or running run), for summaries and figures."""

    def __init__(self, folder: str | Path):
        import h5py
        self.folder = Path(folder)
        path = self.folder / RESULTS if self.folder.is_dir() else self.folder
        self.path = path
        last_err = None
        for _ in range(20):  # the writer holds the file for a moment each generation
            try:
                with h5py.File(path, "r", locking=False) as f:
                    self._read(f)
                return
            except (OSError, KeyError) as err:
                last_err = err
                time.sleep(0.1)
        raise last_err

    def _read(self, f) -> None:
        p = f["parameters"].attrs
        self.experiment = json.loads(p["experiment"])
        self.execution = json.loads(p["execution"])
        self.model = json.loads(p["model"])
        self.objectives = [str(s) for s in p["objectives"]]
        self.granwork_version = str(p["granwork_version"])
        self.lammps_version = str(p["lammps_version"])
        self.name = self.folder.name if self.folder.is_dir() else self.folder.stem
        ind = f["individuals"]
        self.ind = {name: ind[name][...] for name in ind}
        self.ind["engine"] = np.array([s.decode() if isinstance(s, bytes) else str(s) for s in self.ind["engine"]])
        g = f["generations"]
        self.steps = g["step"][...]
        self.offset = g["offset"][...]
        self.count = g["count"][...]
        obs = f["observables"]
        self.best = obs["best_objectives/value"][...]
        self.mean = obs["mean_objectives/value"][...]
        self.evaluations = obs["evaluations/value"][...]
        self.failures = obs["failures/value"][...]
        self.cache_hits = obs["cache_hits/value"][...]
        self.generation_seconds = f["timing/generation_seconds"][...]

    @property
    def generations_done(self) -> int:
        return int(self.steps[-1]) if len(self.steps) else -1

    def rows(self, generation: int, selected_only: bool = True) -> np.ndarray:
        i = int(np.searchsorted(self.steps, generation))
        if i >= len(self.steps) or self.steps[i] != generation:
            raise KeyError(f"generation {generation} is not in the run")
        r = np.arange(self.offset[i], self.offset[i] + self.count[i])
        if selected_only:
            r = r[self.ind["selected"][r] == 1]
        return r

    def material(self, row: int) -> dict:
        """The material file dict of one row (what ``granwork evaluate`` reads)."""
        exp = self.experiment
        d = {"stiffness": [float(v) for v in self.ind["stiffness"][row]],
             "input1": int(self.ind["input1"][row]), "input2": int(self.ind["input2"][row])}
        lat = exp.get("lattice", {})
        rows, cols = lat.get("rows", 5), lat.get("cols", 6)
        if (rows, cols) != (5, 6):
            d["rows"], d["cols"] = rows, cols
        if lat.get("source") is not None:
            d["source"] = lat["source"]
        if exp.get("evolve", {}).get("output") or lat.get("output") is not None:
            d["output"] = int(self.ind["output"][row])
        for key in ("omega", "phase"):
            v = float(self.ind[key][row])
            if not math.isnan(v):
                d[key] = v
        return d
