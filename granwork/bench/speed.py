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


def speed(model: Model, engine_name: str, count: int, omegas: list[float], seed: int = 0) -> dict:
    engine = make_engine(engine_name)
    mats = batch_materials(count + 1, seed)
    times, failed = [], 0
    for i, m in enumerate(mats):
        t0 = time.perf_counter()
        ev = evaluate(m, model, omegas, engine)
        dt = time.perf_counter() - t0
        failed += not ev.ok
        if i > 0:
            times.append(dt)
    errors = []
    for m, ref in reference_materials():
        ev = evaluate(m, model, [w for w in omegas if w in ref], engine)
        for w in ev.gains:
            errors.append(np.max(np.abs(ev.gains[w] / ref[w] - 1)))
    t = np.array(times)
    return {"engine": engine_name, "materials": len(times), "omegas": omegas, "failed": failed,
            "median_s": float(np.median(t)), "q25_s": float(np.percentile(t, 25)),
            "q75_s": float(np.percentile(t, 75)),
            "max_rel_error_vs_published": float(max(errors)) if errors else None,
            "speedup_vs_published": PUBLISHED_SECONDS * len(omegas) / float(np.median(t))}


def format_speed(rows: list[dict]) -> str:
    head = (f"{'engine':8s} {'omegas':>8s} {'n':>4s} {'median s':>10s} {'q25-q75 s':>17s} "
            f"{'x published':>11s} {'max |rel err| vs published gains':>33s}")
    lines = [head, "-" * len(head)]
    for r in rows:
        err = "n/a" if r["max_rel_error_vs_published"] is None else f"{r['max_rel_error_vs_published']:.2e}"
        lines.append(f"{r['engine']:8s} {','.join(f'{w:g}' for w in r['omegas']):>8s} {r['materials']:4d} "
                     f"{r['median_s']:10.4f} {r['q25_s']:8.4f}-{r['q75_s']:<8.4f} "
                     f"{r['speedup_vs_published']:11.0f} {err:>33s}")
    lines.append(f"published simulator: {PUBLISHED_SECONDS} s per material and omega (measured on this machine kind)")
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
