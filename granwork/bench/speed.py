"""Benchmarks: time per material evaluation, with the error against reference numbers.

Timing is the median over a batch evaluated in one process (the first material, which pays for
the LAMMPS start-up, is excluded); these machines are noisy, so medians and quartiles are shown.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from granwork.evaluation import evaluate, make_engine
from granwork.system.material import Material, from_dict
from granwork.system.model import Model

PUBLISHED_SECONDS = 15.5  # the published pure-Python simulator, one material (STACK.md)


def shared_reference() -> Path | None:
    """The published reference data (tests/data of a checkout, or GRANWORK_REFERENCE), if present:
    a wheel does not ship it, and the benchmarks then use random materials only."""
    checkout = Path(__file__).resolve().parents[2] / "tests" / "data"
    for p in (os.environ.get("GRANWORK_REFERENCE"), checkout, Path.cwd() / "tests" / "data"):
        if p and (Path(p) / "reference_gains.json").is_file():
            return Path(p)
    return None


def random_materials(count: int, rng: np.random.Generator, rows: int = 5, cols: int = 6) -> list[Material]:
    """Materials as the paper's random newcomers draw them: stiffness on a 0.1 grid in [1, 10]."""
    out = []
    n = rows * cols
    src, dst = (cols + 1) // 2, n - (cols + 1) // 2
    allowed = [i for i in range(n) if i not in (src, dst)]
    for _ in range(count):
        k = np.round(rng.uniform(1, 10, n), 1)
        i1, i2 = rng.choice(allowed, 2, replace=False)
        out.append(from_dict({"stiffness": k.tolist(), "input1": int(i1), "input2": int(i2),
                              "rows": rows, "cols": cols}))
    return out


def mutation_chain(count: int, rng: np.random.Generator, space=None, pool_size: int = 50) -> list[Material]:
    """Materials in the order an evolution evaluates them: ``pool_size`` random ones, then each
    new one a mutation (afpo.mutate) of a random member of the pool, which it replaces. Port
    mutations (a quarter) keep the stiffnesses, so some relaxations repeat, as in a run."""
    from granwork.evolution import afpo
    space = space or afpo.GenomeSpace()
    pool = [afpo.random_genome(space, rng) for _ in range(min(pool_size, count))]
    out = list(pool)
    while len(out) < count:
        child = afpo.mutate(pool[int(rng.integers(len(pool)))], space, rng)
        pool[int(rng.integers(len(pool)))] = child
        out.append(child)
    return out


def reference_materials() -> list[tuple[Material, dict]]:
    """(material, published gains per omega) from tests/data/reference_gains.json, if present."""
    ref = shared_reference()
    if ref is None:
        return []
    data = json.loads((ref / "reference_gains.json").read_text())
    return [(from_dict(e), {float(w): np.array(g) for w, g in e["gains"].items()}) for e in data["materials"]]


def batch_materials(count: int, seed: int) -> list[Material]:
    ref = shared_reference()
    mats: list[Material] = []
    if ref is not None:
        for s in (1, 2):
            mats += [from_dict(e) for e in json.loads((ref / f"single_nand_seed{s}.json").read_text())["materials"]]
    mats = mats[:count]
    if len(mats) < count:
        mats += random_materials(count - len(mats), np.random.default_rng(seed))
    return mats


def speed(model: Model, engine_name: str, count: int, omegas: list[float], seed: int = 0,
          in_evolution: bool = False, generation: int = 0) -> dict:
    """Time per material of one engine. ``in_evolution``: the materials are a mutation chain
    (``mutation_chain``, after its random start) instead of independent ones, which is what an
    evolution feeds the engine. ``generation`` (linear engine): the chain is taken in batches of
    that many materials, each relaxed together first (``LinearEngine.prefetch``, what a loop that
    hands the engine a generation at a time gets); a material's time is then its share of its
    batch's prefetch plus its own evaluation. CPU time (this process's) is kept beside wall time."""
    engine = make_engine(engine_name)
    if in_evolution:
        start = 50
        mats = mutation_chain(start + count, np.random.default_rng(seed), pool_size=start)
        skip = start
    else:
        mats = batch_materials(count + 1, seed)
        skip = 1  # the first pays for the LAMMPS start-up
    times, cpus, failed = [], [], 0
    share = (0.0, 0.0)
    for i, m in enumerate(mats):
        if generation and (i - skip) % generation == 0 and i >= skip:
            t0, c0 = time.perf_counter(), time.process_time()
            chunk = mats[i:i + generation]
            engine.prefetch(chunk, model.for_omegas(m.lattice, omegas), omegas)
            share = ((time.perf_counter() - t0) / len(chunk), (time.process_time() - c0) / len(chunk))
        t0, c0 = time.perf_counter(), time.process_time()
        ev = evaluate(m, model, omegas, engine)
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        failed += not ev.ok
        if i >= skip:
            times.append(dt + share[0])
            cpus.append(dc + share[1])
    errors = []
    for m, ref in reference_materials():
        ev = evaluate(m, model, [w for w in omegas if w in ref], engine)
        for w in ev.gains:
            errors.append(np.max(np.abs(ev.gains[w] / ref[w] - 1)))
    t = np.array(times)
    label = engine_name + (" (evolution)" if in_evolution else "") + (f" (batches of {generation})" if generation else "")
    return {"engine": engine_name, "label": label, "in_evolution": in_evolution, "generation": generation,
            "materials": len(times), "omegas": omegas, "failed": failed, "mean_s": float(np.mean(t)),
            "median_s": float(np.median(t)), "median_cpu_s": float(np.median(cpus)),
            "q25_s": float(np.percentile(t, 25)),
            "q75_s": float(np.percentile(t, 75)),
            "max_rel_error_vs_published": float(max(errors)) if errors else None,
            "speedup_vs_published": PUBLISHED_SECONDS * len(omegas) / float(np.median(t))}


def format_speed(rows: list[dict]) -> str:
    head = (f"{'engine':42s} {'omegas':>8s} {'n':>4s} {'median s':>10s} {'cpu s':>8s} {'q25-q75 s':>17s} {'mean s':>8s} "
            f"{'x published':>11s} {'max |rel err| vs published gains':>33s}")
    lines = [head, "-" * len(head)]
    for r in rows:
        err = "n/a" if r["max_rel_error_vs_published"] is None else f"{r['max_rel_error_vs_published']:.2e}"
        cpu = r.get("median_cpu_s")
        lines.append(f"{r.get('label', r['engine']):42s} {','.join(f'{w:g}' for w in r['omegas']):>8s} "
                     f"{r['materials']:4d} {r['median_s']:10.5f} {'' if cpu is None else format(cpu, '8.5f'):>8s} "
                     f"{r['q25_s']:8.4f}-{r['q75_s']:<8.4f} {r['mean_s']:8.4f} "
                     f"{r['speedup_vs_published']:11.0f} {err:>33s}")
    lines.append(f"published simulator: {PUBLISHED_SECONDS} s per material and omega (measured on this machine kind)")
    if any(r.get("in_evolution") for r in rows):
        lines.append("(evolution): a mutation chain (each material a mutation of one of the last 50, as in a run; "
                     "the 50 random ones first are not timed)")
    if any(r.get("generation") for r in rows):
        lines.append("(batches of G): the chain relaxed G at a time first (LinearEngine.prefetch, bit-identical "
                     "packings), each material charged its share of that")
    return "\n".join(lines)


SCALE_SIDES = ((5, 6), (10, 10), (20, 20), (40, 40))
FIT_FROM = 100  # disks: the exponent is fitted from 10 x 10 up (the range); 5 x 6 is shown


def scale(model: Model, omegas: list[float], seed: int = 0, sides=SCALE_SIDES, repeats: int = 3,
          engines=("lammps", "linear")) -> list[dict]:
    """Time per material against the number of disks N, with the fitted exponents.

    Wall and CPU time (this process's, all its threads) are both kept: on a shared machine the
    wall time carries other people's load, the CPU time much less of it."""
    rng = np.random.default_rng(seed)
    rows = []
    for engine_name in engines:
        engine = make_engine(engine_name)
        ns, ts, cs = [], [], []
        for rows_, cols in sides:
            mats = random_materials(repeats + 1, rng, rows_, cols)
            times, cpus = [], []
            for i, m in enumerate(mats):
                t0, c0 = time.perf_counter(), time.process_time()
                ev = evaluate(m, model, omegas, engine)
                if i > 0:
                    times.append(time.perf_counter() - t0)
                    cpus.append(time.process_time() - c0)
            n = rows_ * cols
            ns.append(n)
            ts.append(float(np.median(times)))
            cs.append(float(np.median(cpus)))
            rows.append({"engine": engine_name, "rows": rows_, "cols": cols, "n": n, "median_s": ts[-1],
                         "median_cpu_s": cs[-1], "status": ev.status, "reason": ev.reason})
        fit = np.array(ns) >= FIT_FROM
        if fit.sum() < 2:
            fit[:] = True
        slope = float(np.polyfit(np.log(np.array(ns)[fit]), np.log(np.array(ts)[fit]), 1)[0])
        cpu_slope = float(np.polyfit(np.log(np.array(ns)[fit]), np.log(np.array(cs)[fit]), 1)[0])
        for r in rows:
            if r["engine"] == engine_name:
                r["exponent"] = slope
                r["cpu_exponent"] = cpu_slope
                r["fit_from_n"] = int(np.array(ns)[fit].min())
    return rows


def format_scale(rows: list[dict]) -> str:
    head = f"{'engine':8s} {'lattice':>8s} {'N':>6s} {'median s':>10s} {'cpu s':>9s}  status"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['engine']:8s} {r['rows']:>3d} x {r['cols']:<3d} {r['n']:6d} {r['median_s']:10.4f} "
                     f"{r['median_cpu_s']:9.4f}  "
                     f"{r['status']}{'' if r['reason'] is None else ' (' + r['reason'] + ')'}")
    for e in dict.fromkeys(r["engine"] for r in rows):
        r = next(r for r in rows if r["engine"] == e)
        lines.append(f"{e}: time ~ N^{r['exponent']:.2f}, cpu time ~ N^{r['cpu_exponent']:.2f} "
                     f"(least-squares fit of log time on log N, N >= {r['fit_from_n']})")
    return "\n".join(lines)


def rss_mb() -> float:
    """Resident memory of this process in MB (Linux /proc)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def peak_rss_mb() -> float:
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def memory(model: Model, engine_name: str, count: int, omegas: list[float], seed: int = 0,
           checkpoints=(10, 100, 1000)) -> list[dict]:
    """Resident and peak memory after evaluating 10, 100, 1000, ... materials in one process."""
    engine = make_engine(engine_name)
    rng = np.random.default_rng(seed)
    rows, done, failed = [], 0, 0
    marks = sorted({c for c in checkpoints if c <= count} | {count})
    for mark in marks:
        while done < mark:
            ev = evaluate(random_materials(1, rng)[0], model, omegas, engine)
            failed += not ev.ok
            done += 1
        rows.append({"materials": done, "rss_mb": rss_mb(), "peak_rss_mb": peak_rss_mb(), "failed": failed})
    return rows


# --- the evolution master's own cost (granwork bench loop) -----------------------------------

LOOP_POPULATIONS = (50, 200, 500, 2000)
LOOP_OBJECTIVES = (1, 2, 3)


class SyntheticRunner:
    """A runner with no physics: gains are a fixed random smooth function of the genome, so
    selection sees a landscape (ties after the published rounding included) and a run is
    deterministic. ``seconds_in_map`` adds up the time the master spent waiting on it."""
    kind = "synthetic"
    workers = 1

    def __init__(self, n: int, seed: int = 0):
        rng = np.random.default_rng(seed)
        self._w = rng.normal(0.0, 1.0, (8, 4, n)) / np.sqrt(n)  # [omega slot, case, disk]
        self._ports = rng.normal(0.0, 0.3, (8, 4, n))
        self.seconds_in_map = 0.0
        self.cpu_seconds_in_map = 0.0  # this process's CPU time in map (its wall time is the other)

    def map(self, tasks):
        t0, c0 = time.perf_counter(), time.process_time()
        out = []
        for t in tasks:
            d = t.material_dict()
            k = (np.asarray(d["stiffness"]) - 5.5) / 4.5
            gains = {}
            for s, w in enumerate(t.omegas):
                x = self._w[s % 8] @ k + self._ports[s % 8][:, d["input1"]] - self._ports[s % 8][:, d["input2"]]
                gains[w] = (0.6 + 0.5 * np.tanh(x)).tolist()
            out.append({"status": "ok", "reason": None, "gains": gains, "seconds": 0.0, "engine": "linear"})
        self.seconds_in_map += time.perf_counter() - t0
        self.cpu_seconds_in_map += time.process_time() - c0
        return out

    def close(self, cancel: bool = False):
        pass


LOOP_PARTS = (("selection", "_select"), ("scoring", "_score_all"), ("journal", "_journal_line"),
              ("run.h5", "_append_results"), ("checkpoint", "state_json"))


def loop(populations=LOOP_POPULATIONS, objectives=LOOP_OBJECTIVES, generations: int = 20, seed: int = 0,
         fitness: str = "rounded", fill: str = "fronts") -> list[dict]:
    """The master's time per generation (mutation, selection, scoring, journal, run.h5 append,
    checkpoint) against population size and number of objectives, synthetic evaluations.

    For each (population, k) a run of ``generations`` generations after generation 0 is made in a
    temporary folder; a generation's master time is its wall time less the time in the runner.
    Returns one dict per configuration with medians (and quartiles) over the generations, and the
    medians of its parts: CPU seconds of selection (``afpo.select``), scoring, the journal line,
    the run.h5 append and the checkpoint's text; ``other`` the rest of the CPU time (mutation,
    bookkeeping, writing the journal line); ``disk_wait`` the wall time the master waited for the
    previous generation's fsyncs and checkpoint (``runstore.Durability``; they overlap the next
    generation's evaluations, here none).
    """
    import tempfile

    from granwork.evolution.loop import Evolution
    from granwork.evolution.experiment import from_dict as experiment_from_dict
    from granwork.evolution.runstore import RunFolder

    def timed(name: str, part: str):
        base = getattr(Evolution, name)

        def method(self, *args, **kwargs):
            t0 = time.process_time()
            try:
                return base(self, *args, **kwargs)
            finally:
                self.parts[part] += time.process_time() - t0
        return method

    class _TimedEvolution(Evolution):
        parts: dict
        locals().update({name: timed(name, part) for part, name in LOOP_PARTS})

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.parts = dict.fromkeys([p for p, _ in LOOP_PARTS] + ["disk_wait"], 0.0)
            wait = self._durability.wait

            def timed_wait():
                t0 = time.perf_counter()
                try:
                    wait()
                finally:
                    self.parts["disk_wait"] += time.perf_counter() - t0
            self._durability.wait = timed_wait

    rows = []
    labels = ("nand@10", "nand@20", "xor@30")
    for k in objectives:
        for pop in populations:
            exp = experiment_from_dict({"name": "bench-loop", "seed": seed, "population": pop,
                                        "generations": generations, "objectives": list(labels[:k]),
                                        "engine": "linear", "selection": {"fitness": fitness, "fill": fill}})
            runner = SyntheticRunner(exp.genome_space().lattice.n, seed)
            with tempfile.TemporaryDirectory(prefix="granwork-bench-loop-") as tmp:
                folder = RunFolder(Path(tmp) / "run")
                folder.create()
                evo = _TimedEvolution(exp, folder, runner, stream=None)
                evo.start()
                master, cpu, parts = [], [], []
                for _ in range(generations):
                    waited, waited_cpu = runner.seconds_in_map, runner.cpu_seconds_in_map
                    evo.parts = dict.fromkeys(evo.parts, 0.0)
                    t0, c0 = time.perf_counter(), time.process_time()
                    evo.step()
                    # wall time from wall, CPU from CPU: on a loaded machine the map's wall time
                    # exceeds its CPU time, and subtracting it from the CPU left "other" negative
                    master.append(time.perf_counter() - t0 - (runner.seconds_in_map - waited))
                    cpu.append(time.process_time() - c0 - (runner.cpu_seconds_in_map - waited_cpu))
                    parts.append(dict(evo.parts))
                # the run.h5 rows still waiting (loop.H5_BATCH_SECONDS) are the last generation's
                # cost: a run writes them at its end, so the mean over generations counts them
                t0, c0 = time.perf_counter(), time.process_time()
                evo._write_results()
                master[-1] += time.perf_counter() - t0
                cpu[-1] += time.process_time() - c0
                parts[-1]["run.h5"] += time.process_time() - c0
                evo.flush()
            m = np.array(master)
            # means: what a long run pays per generation (the median hides a dear one)
            mean = {key: float(np.mean([p[key] for p in parts])) for key in parts[0]}
            other = float(np.mean(cpu)) - sum(v for key, v in mean.items() if key != "disk_wait")
            rows.append({"population": pop, "objectives": k, "generations": generations,
                         "fitness": fitness, "fill": fill, "mean_s": float(np.mean(m)),
                         "median_s": float(np.median(m)), "q25_s": float(np.percentile(m, 25)),
                         "q75_s": float(np.percentile(m, 75)), "cpu_mean_s": float(np.mean(cpu)),
                         "cpu_median_s": float(np.median(cpu)),
                         "select_median_s": float(np.median([p["selection"] for p in parts])),
                         "select_s": mean["selection"], "scoring_s": mean["scoring"],
                         "journal_s": mean["journal"], "h5_append_s": mean["run.h5"],
                         "checkpoint_s": mean["checkpoint"], "other_s": other, "disk_wait_s": mean["disk_wait"]})
    return rows


def format_loop(rows: list[dict]) -> str:
    head = (f"{'population':>10s} {'objectives':>10s} {'master ms/gen':>13s} {'median':>7s} {'q25-q75 ms':>15s} "
            f"{'cpu ms/gen':>10s} {'select':>7s} {'scoring':>7s} {'journal':>7s} {'run.h5':>6s} "
            f"{'checkpt':>7s} {'other':>6s} {'disk wait':>9s}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['population']:10d} {r['objectives']:10d} {r['mean_s'] * 1e3:13.1f} {r['median_s'] * 1e3:7.1f} "
                     f"{r['q25_s'] * 1e3:7.1f}-{r['q75_s'] * 1e3:<7.1f} {r['cpu_mean_s'] * 1e3:10.1f} "
                     f"{r['select_s'] * 1e3:7.1f} {r['scoring_s'] * 1e3:7.1f} {r['journal_s'] * 1e3:7.1f} "
                     f"{r['h5_append_s'] * 1e3:6.1f} {r['checkpoint_s'] * 1e3:7.1f} {r['other_s'] * 1e3:6.1f} "
                     f"{r['disk_wait_s'] * 1e3:9.1f}")
    r0 = rows[0]
    lines.append(f"mean over {r0['generations']} generations each (median and quartiles beside it); selection "
                 f"fitness {r0['fitness']}, fill {r0['fill']}; synthetic evaluations (their time excluded); "
                 f"master = wall clock, cpu = this process's CPU time; its parts (CPU ms): selection, scoring, "
                 f"the journal line's text, the run.h5 append, the "
                 f"checkpoint's text, other (mutation, bookkeeping); disk wait (wall ms): waiting for the "
                 f"previous generation's fsyncs and checkpoint, which in a run overlap the evaluations")
    return "\n".join(lines)


# --- a linear run against the same evaluations as one batch (granwork bench loop --versus-batch) --

def run_vs_batch(generations: int = 200, population: int = 50, seed: int = 1, experiment: str = "single_nand") -> dict:
    """Wall and CPU time of a linear-engine run (``start`` and ``run`` in this process, serial,
    into a temporary folder) against evaluating the materials it evaluated, in its order, as one
    batch in this process (``evaluate`` with one new ``LinearEngine``, as ``granwork evaluate``
    does), and the time the run spent inside its runner's ``map``.
    """
    import tempfile

    from granwork.evolution import experiment as experiments
    from granwork.evolution.loop import Evolution
    from granwork.evolution.parallel import SerialRunner
    from granwork.evolution.runstore import RunFolder
    from granwork.linear.engine import PREFETCH_BATCH, LinearEngine, prefetch_pairs

    exp = experiments.with_overrides(experiments.load(experiments.builtin(experiment)),
                                     top={"engine": "linear", "generations": generations,
                                          "population": population, "seed": seed})

    class _Recording(SerialRunner):
        def __init__(self):
            super().__init__()
            self.tasks, self.wall, self.cpu = [], 0.0, 0.0

        def map(self, tasks):
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                return super().map(tasks)
            finally:
                self.wall += time.perf_counter() - t0
                self.cpu += time.process_time() - c0
                self.tasks += tasks

    runner = _Recording()
    with tempfile.TemporaryDirectory(prefix="granwork-bench-run-") as tmp:
        folder = RunFolder(Path(tmp) / "run")
        folder.create()
        evo = Evolution(exp, folder, runner, stream=None)
        t0, c0 = time.perf_counter(), time.process_time()
        evo.start()
        evo.run()
        run_wall, run_cpu = time.perf_counter() - t0, time.process_time() - c0
    mats = [from_dict(t.material_dict()) for t in runner.tasks]
    model, omegas = evo.model, [list(t.omegas) for t in runner.tasks]
    engine = LinearEngine()
    t0, c0 = time.perf_counter(), time.process_time()
    for i, (m, ws) in enumerate(zip(mats, omegas)):
        if i % PREFETCH_BATCH == 0:  # as granwork evaluate --batch does
            prefetch_pairs(engine, [(mi, model, wi) for mi, wi in zip(mats[i:i + PREFETCH_BATCH],
                                                                         omegas[i:i + PREFETCH_BATCH])])
        evaluate(m, model, ws, engine)
    batch_wall, batch_cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"experiment": experiment, "generations": generations, "population": population, "seed": seed,
            "evaluations": len(mats), "run_s": run_wall, "run_cpu_s": run_cpu, "in_map_s": runner.wall,
            "in_map_cpu_s": runner.cpu, "batch_s": batch_wall, "batch_cpu_s": batch_cpu,
            "ratio": run_wall / batch_wall, "cpu_ratio": run_cpu / batch_cpu}


def format_run_vs_batch(rows: list[dict]) -> str:
    r0 = rows[0]
    head = (f"{'':>6s} {'run s':>8s} {'in map s':>9s} {'master s':>9s} {'batch s':>8s} {'run/batch':>9s} "
            f"{'ms/eval run':>11s} {'ms/eval batch':>13s}")
    lines = [f"linear {r0['experiment']} run, population {r0['population']}, {r0['generations']} generations, "
             f"against its {r0['evaluations']} evaluations as one batch (wall; CPU below each)", head, "-" * len(head)]
    for i, r in enumerate(rows):
        n = r["evaluations"]
        lines.append(f"{'wall':>6s} {r['run_s']:8.2f} {r['in_map_s']:9.2f} {r['run_s'] - r['in_map_s']:9.2f} "
                     f"{r['batch_s']:8.2f} {r['ratio']:9.3f} {r['in_map_s'] / n * 1e3:11.3f} {r['batch_s'] / n * 1e3:13.3f}")
        lines.append(f"{'cpu':>6s} {r['run_cpu_s']:8.2f} {r['in_map_cpu_s']:9.2f} "
                     f"{r['run_cpu_s'] - r['in_map_cpu_s']:9.2f} {r['batch_cpu_s']:8.2f} {r['cpu_ratio']:9.3f} "
                     f"{r['in_map_cpu_s'] / n * 1e3:11.3f} {r['batch_cpu_s'] / n * 1e3:13.3f}")
    if len(rows) > 1:
        lines.append(f"median run/batch over {len(rows)} repeats: wall {np.median([r['ratio'] for r in rows]):.3f}, "
                     f"cpu {np.median([r['cpu_ratio'] for r in rows]):.3f}")
    return "\n".join(lines)
