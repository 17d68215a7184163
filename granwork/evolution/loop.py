"""The AFPO loop: ask (mutate, add a newcomer), evaluate new genomes once, select, record, checkpoint.

One ``numpy.random.Generator`` in the master draws everything, in a fixed order per generation:
for each of the ``population - 1`` offspring its parent (uniform over the population sorted by
id) then its mutation, then the newcomer's genome. Evaluations are deterministic and come back in
submission order, so a run is the same serially, with ``--workers N`` or under mpiexec, and the
same after any number of kills and resumes (the RNG's ``bit_generator.state`` is checkpointed).

Ages (textbook AFPO): at the start of a generation every member's age grows by 1; an offspring
inherits its parent's age; the newcomer has age 0; generation 0's random individuals age 0.
Lineage: every individual has an id (creation order), its parent's id (-1 for a random one) and
its clade (the id of the random individual its lineage started from).

Engines: ``lammps`` or ``linear`` score everything; ``auto`` screens with ``linear`` and confirms
with ``lammps`` each generation's best individual of every objective and, in the last generation,
the whole Pareto front, again until the front (which MD values can change) is all MD-scored (a
confirmed individual's objectives are its MD values from then on).
Every result is cached by genome and engine; an unchanged genome is never simulated twice.
"""
from __future__ import annotations

import contextlib
import functools
import math
import signal
import sys
import time
from itertools import chain
from dataclasses import dataclass, field
from importlib import metadata
from json.encoder import encode_basestring_ascii

import numpy as np

from granwork import __version__
from granwork.evolution import afpo, memetic
from granwork.measure import objectives as objmod
from granwork.evolution.experiment import Experiment
from granwork.system.material import Material, from_dict
from granwork.evolution.parallel import Task, material_dict
from granwork.measure.errors import LINEAR_TRUST  # auto: a linear result estimated above it goes to MD
from granwork.evolution.runstore import Durability, RunFolder, append_generations, dumps, init_results, rebuild_results

CONFIRM_ENGINE = "lammps"
SCREEN_ENGINE = "linear"
# run.h5 is appended once this long after the last append (and at the end, and on Ctrl-C or
# SIGTERM), or once this many rows wait (a memory bound, ~10 MB of columns for 5 x 6 disks): an
# append costs about the same for one generation as for twenty (per dataset written), so a linear
# run at population 50 (~50 ms a generation) appends every ~20 generations, an MD run every one
H5_BATCH_ROWS = 20000
H5_BATCH_SECONDS = 1.0


@dataclass
class Individual:
    id: int
    parent: int
    clade: int
    age: int
    material: Material
    result: dict | None = None  # {"status", "reason", "gains": {omega: [4]} | None, "engine"}
    objectives: np.ndarray | None = None  # [k]
    gains: np.ndarray | None = None  # [k, 4]
    raw: np.ndarray | None = None  # [k] the objectives on unrounded gains (selection may use them)
    evaluated: bool = False  # simulated in the current generation
    seconds: float = 0.0
    rank: int = 0
    selected: bool = False
    pareto: bool = False
    # JSON text made once per individual (a member is recorded and checkpointed every generation
    # it lives; only its age, selection, rank and timing change): ``_texts`` of the material, and
    # the result-dependent parts, made again when ``auto`` replaces the result with MD's
    _material_dict: dict | None = field(default=None, repr=False, compare=False)
    _fixed_json: tuple | None = field(default=None, repr=False, compare=False)
    _tail: tuple | None = field(default=None, repr=False, compare=False)
    _state_tail: tuple | None = field(default=None, repr=False, compare=False)

    def material_dict(self) -> dict:
        """``material.to_dict()`` plus rows and cols, made once (the material never changes).
        Callers must not modify it."""
        if self._material_dict is None:
            self._material_dict = material_dict(self.material)
        return self._material_dict

    def _fixed(self) -> tuple:
        """(lineage text, the record's material-and-output text, the checkpoint's material text,
        genome key, output index)."""
        if self._fixed_json is None:
            record_m, state_m, key = material_texts(self.material)
            out = self.material.output_index
            self._fixed_json = (f'{{"id":{int(self.id)},"parent":{int(self.parent)},"clade":{int(self.clade)}',
                                f'"material":{record_m},"output":{int(out)}', state_m, key, out)
        return self._fixed_json

    def key(self) -> str:
        """``afpo.genome_key`` of the material."""
        return self._fixed()[3]

    def output_index(self) -> int:
        return self._fixed()[4]

    def _json_tail(self) -> str:
        """The record's text from ``status`` to ``error_estimate``."""
        t = self._tail  # (result, objectives, gains, text): the text while those are the same objects
        if t is None or t[0] is not self.result or t[1] is not self.objectives or t[2] is not self.gains:
            t = self._tail = (self.result, self.objectives, self.gains,
                              _tail_text(self.result, self.objectives, self.gains))
        return t[3]

    def record(self) -> dict:
        g = [[None if math.isnan(v) else float(v) for v in row] for row in self.gains]
        return {"id": self.id, "parent": self.parent, "clade": self.clade, "age": self.age,
                "material": self.material.to_dict(), "output": self.material.output_index,
                "selected": self.selected, "rank": self.rank, "pareto": self.pareto,
                "evaluated": self.evaluated, "status": self.result["status"],
                "reason": self.result["reason"], "engine": self.result["engine"],
                "objectives": [float(v) for v in self.objectives], "gains": g,
                "error_estimate": self.result.get("error_estimate"),
                "seconds": round(self.seconds, 6)}

    def record_json(self) -> str:
        """``dumps(self.record())``, the same text, from the fragments."""
        fixed = self._fixed_json or self._fixed()
        return (f'{fixed[0]},"age":{int(self.age)},{fixed[1]},"selected":{_JSON_BOOL[self.selected]},'
                f'"rank":{int(self.rank)},"pareto":{_JSON_BOOL[self.pareto]},'
                f'"evaluated":{_JSON_BOOL[self.evaluated]},{self._json_tail()},'
                f'"seconds":{float.__repr__(round(float(self.seconds), 6))}}}')

    def state(self) -> dict:
        """What the checkpoint keeps of a population member."""
        return {"id": self.id, "parent": self.parent, "clade": self.clade, "age": self.age,
                "material": self.material_dict(), "result": result_to_json(self.result)}

    def state_json(self) -> str:
        """``dumps(self.state())``, the same text, from the fragments."""
        if self._state_tail is None or self._state_tail[0] is not self.result:
            self._state_tail = (self.result, dumps(result_to_json(self.result)))
        lineage, _, material = self._fixed()[:3]
        return f'{lineage},"age":{int(self.age)},"material":{material},"result":{self._state_tail[1]}}}'


def _tail_text(r: dict, objectives: np.ndarray, gains: np.ndarray) -> str:
    """``dumps`` of the record's entries status ... error_estimate, without the braces, written
    directly (json writes a float as ``float.__repr__``, NaN gains as null)."""
    obj = objectives.tolist()
    flat = gains.tolist()
    est = r.get("error_estimate")
    # python's checks on the few numbers: numpy's isinf/isnan cost more on arrays this small
    values = list(chain.from_iterable(flat))
    finite = all(map(math.isfinite, values))
    if not (all(map(math.isfinite, obj)) and (finite or not any(map(math.isinf, values)))
            and (est is None or (type(est) is float and math.isfinite(est)))
            and all(type(r[key]) is str or r[key] is None for key in ("status", "reason", "engine"))):
        g = [[None if math.isnan(v) else v for v in row] for row in flat]
        return dumps({"status": r["status"], "reason": r["reason"], "engine": r["engine"],
                      "objectives": obj, "gains": g, "error_estimate": est})[1:-1]
    if not finite:  # NaN gains (no inf: above), json's null
        rows = ",".join("[" + ",".join("null" if v != v else float.__repr__(v) for v in row) + "]" for row in flat)
    else:
        rows = "[" + "],[".join(",".join(map(float.__repr__, row)) for row in flat) + "]"
    return (f'"status":{_json_str(r["status"])},"reason":{_json_str(r["reason"])},'
            f'"engine":{_json_str(r["engine"])},"objectives":[{",".join(map(float.__repr__, obj))}],'
            f'"gains":[{rows}],"error_estimate":{"null" if est is None else float.__repr__(est)}')


def _json_str(v: str | None) -> str:
    return "null" if v is None else encode_basestring_ascii(v)


class _FloatTexts(dict):
    """``float.__repr__`` of stiffnesses, remembered: a run's genomes share few values (the 0.1
    grid has 91; a child keeps all but one of its parent's), and a lookup costs a quarter of a
    repr. Positive floats only (0.0 and -0.0 are one key with two texts); bounded."""
    LIMIT = 1 << 16

    def __missing__(self, v: float) -> str:
        text = float.__repr__(v)
        if v > 0.0 and len(self) < self.LIMIT:
            self[v] = text
        return text


_FLOAT_TEXT = _FloatTexts()


def material_texts(m: Material) -> tuple[str, str, str]:
    """``dumps(m.to_dict())``, ``dumps(m.to_dict() | {"rows": m.rows, "cols": m.cols})`` and
    ``afpo.genome_key(m)``, the same texts, with the stiffnesses encoded once (they are most of
    each; ``float.__repr__`` is how json writes a float)."""
    try:
        if m.scoring is not None or set(map(type, m.stiffness)) != {float}:
            raise TypeError
        k = ",".join(map(_FLOAT_TEXT.__getitem__, m.stiffness))
        opt = [(name, dumps(v)) for name in ("source", "output", "omega", "phase")
               if (v := getattr(m, name)) is not None]
        ports = f'"input1":{int.__repr__(m.input1)},"input2":{int.__repr__(m.input2)}'
        shape = f'"rows":{int.__repr__(m.rows)},"cols":{int.__repr__(m.cols)}'
    except TypeError:  # anything json would write otherwise (not a float, a numpy scalar, scoring)
        d = m.to_dict()
        return dumps(d), dumps(d | {"rows": m.rows, "cols": m.cols}), afpo.genome_key(m)
    extra = "".join(f',"{name}":{v}' for name, v in opt)
    if (m.rows, m.cols) != (5, 6):
        record = state = f'{{"stiffness":[{k}],{ports},{shape}{extra}}}'
    else:
        record = f'{{"stiffness":[{k}],{ports}{extra}}}'
        state = f'{{"stiffness":[{k}],{ports}{extra},{shape}}}'
    # genome_key's sorted keys: cols, input1, input2, omega, output, phase, rows, source, stiffness
    o = dict(opt)
    mid = "".join(f'"{name}":{o[name]},' for name in ("omega", "output", "phase") if name in o)
    src = f'"source":{o["source"]},' if "source" in o else ""
    key = (f'{{"cols":{int.__repr__(m.cols)},{ports},{mid}"rows":{int.__repr__(m.rows)},{src}'
           f'"stiffness":[{k}]}}')
    return record, state, key


_JSON_BOOL = {False: "false", True: "true"}


def result_to_json(r: dict) -> dict:
    out = dict(r)
    out["gains"] = None if r["gains"] is None else [[w, list(g)] for w, g in r["gains"].items()]
    out.pop("seconds", None)
    return out


def result_from_json(r: dict) -> dict:
    out = dict(r)
    out["gains"] = None if r["gains"] is None else {float(w): list(g) for w, g in r["gains"]}
    return out


def versions() -> dict:
    return dict(_versions())


@functools.lru_cache(maxsize=1)
def _versions() -> dict:
    # the metadata lookup scans every installed distribution (~6 ms); it is written every generation
    try:
        lmp = metadata.version("lammps")
    except metadata.PackageNotFoundError:
        lmp = "not installed"
    return {"granwork_version": __version__, "lammps_version": lmp}


class Interrupts:
    """SIGINT and SIGTERM raise KeyboardInterrupt, except inside ``critical()`` where they wait."""

    def __init__(self):
        self.signum = None
        self._critical = 0
        self._pending = False
        self._old = {}

    def install(self):
        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, self._handle)
        return self

    def restore(self):
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old = {}

    def _handle(self, signum, frame):
        self.signum = signum
        if self._critical:
            self._pending = True
        else:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def critical(self):
        self._critical += 1
        try:
            yield
        finally:
            self._critical -= 1
            if not self._critical and self._pending:
                self._pending = False
                raise KeyboardInterrupt


def _fmt_seconds(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    if s >= 60:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s}s"


class Evolution:
    """One run: ``start()`` (generation 0) or ``resume()``, then ``run()`` to the last generation."""

    def __init__(self, exp: Experiment, folder: RunFolder, runner, stream=sys.stderr, interrupts=None,
                 execution: dict | None = None):
        self.exp = exp
        self.folder = folder
        self.runner = runner
        self.stream = stream
        self.interrupts = interrupts or Interrupts()
        self.model = exp.model_settings()
        self.space = exp.genome_space()
        self.objectives = exp.objective_list()
        self.labels = [o.label for o in self.objectives]
        self.k = len(self.objectives)
        self.n = self.space.lattice.n
        self.execution = execution or {}
        self.rng = np.random.default_rng(exp.seed)
        self.generation = -1
        self.next_id = 0
        self.population: list[Individual] = []
        self.cache: dict[str, dict[str, dict]] = {}  # genome key -> engine -> result
        self.counters = {"evaluations": 0, "failures": 0, "cache_hits": 0}
        if exp.polish:
            self.counters["polish_evaluations"] = 0  # memetic.py adds the polish's linear evaluations
        self.journal_bytes = 0
        self._session_evals = 0
        self._session_start = time.perf_counter()
        self._session_gens = 0
        self._live = False
        self._durability = Durability(folder)
        self._h5_pending: list[tuple] = []  # generations journaled but not yet appended to run.h5
        self._h5_rows = 0
        self._h5_written = time.perf_counter()
        self._task_model_of: tuple | None = None  # (model, objectives, model dict, {material omega: frequencies})

    # --- setup -------------------------------------------------------------------------------
    def header(self) -> dict:
        return {"experiment": self.exp.science(), "execution": self.execution,
                "model": self.model.to_dict(), "objectives": self.labels, "seed": self.exp.seed,
                **versions()}

    def _new(self, parent: Individual | None, material: Material, age: int) -> Individual:
        i = self.next_id
        self.next_id += 1
        if parent is None:
            return Individual(i, -1, i, age, material)
        return Individual(i, parent.id, parent.clade, age, material)

    def start(self) -> None:
        """Generation 0: ``population`` random individuals, evaluated, recorded, checkpointed."""
        self.folder.log(f"start {self.exp.run_name()}: {dumps(self.exp.science())}")
        init_results(self.folder.results_path, self.header())
        self.folder.journal_path.write_bytes(b"")
        t0 = time.perf_counter()
        self.generation = 0
        pool = [self._new(None, afpo.random_genome(self.space, self.rng), 0) for _ in range(self.exp.population)]
        self._evaluate(pool)
        try:
            self._finish_generation(pool, t0)
        finally:
            self.flush()  # the run exists (its checkpoint is on disk) once start returns or is interrupted

    def resume(self) -> None:
        """State from the checkpoint; journal truncated to it and run.h5 rebuilt from it."""
        st = self.folder.read_checkpoint()
        self.generation = st["generation"]
        self.next_id = st["next_id"]
        self.rng.bit_generator.state = st["rng"]
        self.counters = dict(st["counters"])
        self.journal_bytes = st["journal_bytes"]
        gens = self.folder.read_journal(self.journal_bytes)
        if not gens or gens[-1]["generation"] != self.generation:
            raise RuntimeError("the journal does not match the checkpoint")
        for gen in gens:
            for r in gen["pool"]:
                if r["evaluated"]:
                    self._cache_put(self._key_of(r["material"]), self._result_of_record(r))
        self.population = []
        for p in st["population"]:
            m = from_dict(p["material"])
            ind = Individual(p["id"], p["parent"], p["clade"], p["age"], m, result_from_json(p["result"]))
            self.population.append(ind)
        self._score_all(self.population)
        rebuild_results(self.folder.results_path, self.header(), gens, self.k, self.n, self.folder.on_event)
        self.folder.log(f"resumed at generation {self.generation} ({self.runner.kind}, {self.runner.workers} workers)")

    def _key_of(self, material: dict) -> str:
        return afpo.genome_key(from_dict(material | {"rows": self.space.rows, "cols": self.space.cols}))

    def _result_of_record(self, r: dict) -> dict:
        if r["status"] != "ok":
            return {"status": r["status"], "reason": r["reason"], "gains": None, "engine": r["engine"]}
        w_m = r["material"].get("omega")
        gains = {}
        for o, g in zip(self.objectives, r["gains"]):
            gains[o.drive(w_m, self.model.omega)] = [float(v) for v in g]
        return {"status": "ok", "reason": None, "gains": gains, "engine": r["engine"],
                "error_estimate": r.get("error_estimate")}

    # --- evaluation --------------------------------------------------------------------------
    def _cache_put(self, key: str, result: dict) -> None:
        kept = dict(result)  # the same entries in the same order as a comprehension, at a seventh of its cost
        kept.pop("seconds", None)
        self.cache.setdefault(key, {})[result["engine"]] = kept

    def _cached(self, key: str, engines: tuple[str, ...]) -> dict | None:
        entry = self.cache.get(key, {})
        for e in engines:
            if e in entry:
                return entry[e]
        return None

    def _engines(self) -> tuple[str, ...]:
        """Engines whose results an individual may use, preferred first; the last one screens."""
        if self.exp.engine == "auto":
            return (CONFIRM_ENGINE, SCREEN_ENGINE)
        return (self.exp.engine,)

    def _score(self, ind: Individual) -> None:
        self._score_all([ind])

    def _score_all(self, inds: list[Individual]) -> None:
        """Objectives (rounded as the model says), gains and, unless selection uses only the
        rounded values, the unrounded objectives of every individual, from its result."""
        gains = [i.result["gains"] if i.result["status"] == "ok" else None for i in inds]
        ws = [i.material.omega for i in inds]
        obj, g = objmod.score_many(self.objectives, gains, ws, self.model.omega, self.model.rounding)
        raw = None
        if self.exp.selection_fitness() != "rounded":  # rounded: selection and the best use only those
            raw = objmod.score_many(self.objectives, gains, ws, self.model.omega, None)[0]
        limit = self.exp.max_error_estimate()
        if limit is not None:
            # refused: its gains are kept in the record, its objectives are a failure's. Only linear
            # results: their estimate is the linear model's validity (the predicted contact
            # opening); an MD result's is its numerical error (published fidelity: 5e-2 on every
            # material), and MD is the model the linear engine stands in for
            bad = np.array([i.result["status"] == "ok" and i.result.get("engine") == "linear"
                            and (i.result.get("error_estimate") or 0.0) > limit for i in inds])
            obj[bad] = objmod.WORST
            if raw is not None:
                raw[bad] = objmod.WORST
        for j, ind in enumerate(inds):
            ind.objectives, ind.gains = obj[j], g[j]
            ind.raw = None if raw is None else raw[j]

    def _select(self, pool: list[Individual]) -> afpo.Selection:
        """AFPO selection on (age, objectives) as ``[selection] fitness`` says (experiment.py)."""
        ages = np.array([i.age for i in pool])
        ids = np.array([i.id for i in pool])
        mode, fill = self.exp.selection_fitness(), self.exp.selection_fill()
        rounded = None if mode == "unrounded" else np.array([i.objectives for i in pool])
        raw = None if mode == "rounded" else np.array([i.raw for i in pool])
        if mode == "unrounded":
            return afpo.select(ages, raw, ids, self.exp.population, fill=fill)
        if mode == "tiebreak":
            return afpo.select(ages, rounded, ids, self.exp.population, tiebreak=raw, fill=fill)
        return afpo.select(ages, rounded, ids, self.exp.population, fill=fill)

    def _run_tasks(self, inds: list[Individual], engine: str, use_cache: tuple[str, ...]) -> None:
        """Results for ``inds`` from the cache or from one batch of evaluations on ``engine``."""
        todo: dict[str, Task] = {}
        keys = []
        model, drives = self._task_model()
        for ind in inds:
            key = ind.key()
            keys.append(key)
            if self._cached(key, use_cache) is None and key not in todo:
                w_m = ind.material.omega
                if w_m not in drives:
                    drives[w_m] = tuple(objmod.drive_frequencies(self.objectives, w_m, self.model.omega))
                todo[key] = Task(None, model, drives[w_m], engine, ind.material)  # the dict only if pickled
        fresh = {}
        if todo:
            self.folder.on_event("evaluating", self.generation)
            results = self.runner.map(list(todo.values()))
            for key, res in zip(todo, results):
                fresh[key] = res
                self._cache_put(key, res)
                self.counters["evaluations"] += 1
                self._session_evals += 1
                if res["status"] != "ok":
                    self.counters["failures"] += 1
        seen = set()
        for ind, key in zip(inds, keys):
            if key in fresh and key not in seen:
                seen.add(key)
                ind.result = dict(fresh[key])
                ind.seconds = float(fresh[key]["seconds"])
                ind.evaluated = True
            else:
                ind.result = dict(self._cached(key, use_cache))
                ind.evaluated = False
                ind.seconds = 0.0
                self.counters["cache_hits"] += 1
        self._score_all(inds)

    def _task_model(self) -> tuple[dict, dict]:
        """The tasks' model dict (one, shared by every task of the run: nobody modifies it) and
        the frequencies to run per material omega, made again only if ``self.model`` is replaced
        (``asdict`` of the model every generation was 0.1 ms)."""
        made = self._task_model_of
        if made is None or made[0] is not self.model or made[1] is not self.objectives:
            made = self._task_model_of = (self.model, self.objectives, self.model.to_dict(), {})
        return made[2], made[3]

    def _evaluate(self, inds: list[Individual]) -> None:
        engines = self._engines()
        self._run_tasks(inds, engines[-1], engines)
        if self.exp.engine == "auto":
            # the screen is only as good as the linear model: where it predicts opening contacts,
            # MD scores the candidate before selection sees it
            doubtful = [i for i in inds if i.result["engine"] == SCREEN_ENGINE
                        and (i.result.get("error_estimate") or 0.0) > LINEAR_TRUST]
            self._confirm(doubtful)

    def _confirm(self, inds: list[Individual]) -> None:
        """``auto``: MD for those of ``inds`` not yet scored by it (their objectives replaced)."""
        todo = [i for i in inds if i.result["engine"] != CONFIRM_ENGINE]
        if not todo:
            return
        before = {i.id: i.evaluated for i in todo}
        self._run_tasks(todo, CONFIRM_ENGINE, (CONFIRM_ENGINE,))
        for i in todo:
            i.evaluated = i.evaluated or before[i.id]

    # --- one generation ----------------------------------------------------------------------
    def step(self) -> None:
        t0 = time.perf_counter()
        self.generation += 1
        for ind in self.population:
            ind.age += 1
            ind.evaluated = False
            ind.seconds = 0.0
        size = self.exp.population
        offspring = []
        for _ in range(size - 1):
            parent = self.population[int(self.rng.integers(size))]
            child = afpo.mutate(parent.material, self.space, self.rng)
            offspring.append(self._new(parent, child, parent.age))
        newcomer = self._new(None, afpo.random_genome(self.space, self.rng), 0)
        new = offspring + [newcomer] + memetic.polished_children(self)  # [polish] table: memetic.py
        new += memetic.search_children(self)  # [polish] search: the last generation's port search
        final = memetic.final_children(self)  # [polish] final: the last generation's MD-checked polish
        new += final
        self._evaluate(new)
        if self.exp.engine == "auto":
            self._confirm(final)  # polished against MD: the screen would only blur them
        self._finish_generation(self.population + new, t0)

    def _best_rows(self, inds: list[Individual]) -> list[Individual]:
        out = []
        for j in range(self.k):
            if self.exp.selection_fitness() == "rounded":
                best = min(inds, key=lambda i: (i.objectives[j], i.id))
            else:
                best = min(inds, key=lambda i: (i.objectives[j], i.raw[j], i.id))
            if best not in out:
                out.append(best)
        return out

    def _finish_generation(self, pool: list[Individual], t0: float) -> None:
        sel = self._select(pool)
        for ind, rank in zip(pool, sel.rank.tolist()):
            ind.rank = rank
            ind.selected = False
            ind.pareto = False
        survivors = [pool[i] for i in sel.keep]
        for ind in survivors:
            ind.selected = True
        if self.exp.engine == "auto":
            self._confirm(self._best_rows(survivors))
            if self.generation == self.exp.generations:
                # MD values replace linear ones, so the front can change: confirm until it is all MD
                while True:
                    front = afpo.pareto_front(np.array([i.objectives for i in survivors]),
                                              np.array([i.id for i in survivors]))
                    todo = [survivors[i] for i in front if survivors[i].result["engine"] != CONFIRM_ENGINE]
                    if not todo:
                        break
                    self._confirm(todo)
        objectives = np.array([i.objectives for i in survivors])
        front = afpo.pareto_front(objectives, np.array([i.id for i in survivors]))
        for i in front:
            survivors[i].pareto = True
        self.population = survivors
        gen = {"generation": self.generation, "seconds": round(time.perf_counter() - t0, 6), **self.counters}
        line = self._journal_line(pool, gen)
        with self.interrupts.critical():
            self.journal_bytes = self.folder.append_journal_line(line, self.generation, sync=False)
            self._append_results(pool, gen, last=self.generation >= self.exp.generations)
            # journal fsync and checkpoint in a thread, overlapping the next generation (runstore.Durability)
            self._durability.submit(self.state_json(), self.generation)
        self._session_gens += 1
        self._progress(gen, objectives.min(axis=0).tolist())

    def _journal_line(self, pool: list[Individual], gen: dict) -> bytes:
        """``dumps(gen | {"pool": records})`` (generation, pool, seconds, counters) and a newline,
        made from each member's JSON fragments."""
        rest = dumps({k: v for k, v in gen.items() if k != "generation"})
        records = ",".join([i.record_json() for i in pool])
        return f'{{"generation":{gen["generation"]},"pool":[{records}],{rest[1:]}\n'.encode()

    def _append_results(self, pool: list[Individual], gen: dict, last: bool = False) -> None:
        """The generation's rows (columns made here; ``rebuild_results`` makes the same from the
        journal's records: tests check both agree) to run.h5, several generations per append
        where generations are quick (``H5_BATCH_ROWS``, ``H5_BATCH_SECONDS``): the file's cost is
        per dataset written, ~45 datasets, most of a small generation's master time. The journal
        is the record: a kill leaves run.h5 behind the checkpoint at most that much, and
        ``--resume`` rebuilds run.h5 from the journal anyway."""
        self._h5_pending.append((gen, *self._columns(pool)))
        self._h5_rows += len(pool)
        if last or self._h5_rows >= H5_BATCH_ROWS or time.perf_counter() - self._h5_written >= H5_BATCH_SECONDS:
            self._write_results()

    def _write_results(self) -> None:
        if self._h5_pending:
            append_generations(self.folder.results_path, self._h5_pending, self.k, self.folder.on_event)
        self._h5_pending, self._h5_rows, self._h5_written = [], 0, time.perf_counter()

    def _columns(self, pool: list[Individual]) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """run.h5's columns of one generation's rows (``runstore._columns`` of its journal
        record: the same names, dtypes and values) and the rows' seconds."""
        m = len(pool)
        mats = [i.material for i in pool]
        res = [i.result for i in pool]
        cols = {
            "generation": np.full(m, self.generation, dtype=np.int32),
            "id": np.array([i.id for i in pool], dtype=np.int64),
            "parent": np.array([i.parent for i in pool], dtype=np.int64),
            "clade": np.array([i.clade for i in pool], dtype=np.int64),
            "age": np.array([i.age for i in pool], dtype=np.int32),
            "selected": np.array([i.selected for i in pool], dtype=np.uint8),
            "rank": np.array([i.rank for i in pool], dtype=np.int32),
            "pareto": np.array([i.pareto for i in pool], dtype=np.uint8),
            "evaluated": np.array([i.evaluated for i in pool], dtype=np.uint8),
            "failed": np.array([r["status"] != "ok" for r in res], dtype=np.uint8),
            "engine": np.array([r["engine"] for r in res], dtype=object),
            "stiffness": np.array([x.stiffness for x in mats], dtype=float).reshape(m, self.n),
            "input1": np.array([x.input1 for x in mats], dtype=np.int32),
            "input2": np.array([x.input2 for x in mats], dtype=np.int32),
            "output": np.array([i.output_index() for i in pool], dtype=np.int32),
            "omega": np.array([x.omega for x in mats], dtype=float).reshape(m),
            "phase": np.array([x.phase for x in mats], dtype=float).reshape(m),
            "objectives": np.array([i.objectives for i in pool], dtype=float).reshape(m, self.k),
            "gains": np.array([i.gains for i in pool], dtype=float).reshape(m, self.k, 4),
            "error_estimate": np.array([r.get("error_estimate") for r in res], dtype=float).reshape(m),
        }
        return cols, np.array([round(i.seconds, 6) for i in pool], dtype=float)

    @functools.cached_property
    def _experiment_dict(self) -> dict:
        """``exp.to_dict()`` (a frozen dataclass: asdict once, not every checkpoint); read only."""
        return self.exp.to_dict()

    def _state_parts(self) -> tuple[dict, dict]:
        """The checkpoint's entries before and after ``population``."""
        from granwork.evolution.runstore import FORMAT, FORMAT_VERSION
        head = {"format": FORMAT, "version": FORMAT_VERSION, "experiment": self._experiment_dict,
                "generation": self.generation, "next_id": self.next_id,
                "rng": self.rng.bit_generator.state, "counters": self.counters,
                "journal_bytes": self.journal_bytes,
                "complete": self.generation >= self.exp.generations}
        return head, versions()

    def state(self) -> dict:
        head, tail = self._state_parts()
        return head | {"population": [i.state() for i in self.population]} | tail

    @functools.cached_property
    def _experiment_json(self) -> str:
        return dumps(self._experiment_dict)

    def state_json(self) -> str:
        """``dumps(self.state())``, the same text, with the members' from their fragments and
        the experiment's text made once (json writes an object as its entries' texts joined)."""
        head, tail = self._state_parts()
        entries = ",".join(f"{dumps(key)}:{self._experiment_json if key == 'experiment' else dumps(value)}"
                           for key, value in head.items())
        members = ",".join([i.state_json() for i in self.population])
        after = dumps(tail)
        return f'{{{entries},"population":[{members}]{"}" if after == "{}" else "," + after[1:]}'

    # --- progress ----------------------------------------------------------------------------
    def _progress(self, record: dict, best: list[float]) -> None:
        """The log's line (and the terminal's); ``best``: each objective's lowest value in the
        population."""
        elapsed = time.perf_counter() - self._session_start
        rate = self._session_evals / elapsed if elapsed > 0 else float("nan")
        left = self.exp.generations - self.generation
        eta = elapsed / self._session_gens * left if self._session_gens else float("nan")
        bests = "  ".join(f"{lab}={v:.2f}" for lab, v in zip(self.labels, best))
        line = (f"gen {self.generation}/{self.exp.generations}  best {bests}  "
                f"evals {self.counters['evaluations']} ({rate:.1f}/s)  cached {self.counters['cache_hits']}  "
                f"failed {self.counters['failures']}  left {_fmt_seconds(eta)}")
        self.folder.log(line)
        if self.stream is None:
            return
        if getattr(self.stream, "isatty", lambda: False)():
            self.stream.write("\r\033[K" + line)
            self._live = True
            if left == 0:
                self.stream.write("\n")
                self._live = False
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def end_line(self) -> None:
        if self._live and self.stream is not None:
            self.stream.write("\n")
            self._live = False

    def flush(self) -> None:
        """run.h5 appended with every generation journaled, and the last generation's checkpoint
        on disk (``Durability``)."""
        with self.interrupts.critical():
            try:
                self._write_results()
            finally:
                self._durability.close()

    def run(self) -> None:
        try:
            while self.generation < self.exp.generations:
                self.step()
        except BaseException:
            # the checkpoint in flight lands before the caller reports where the run stands;
            # an error of its own is secondary (the one before it stands)
            try:
                self.flush()
            except Exception:  # noqa: BLE001
                pass
            raise
        self.flush()
        self.end_line()
