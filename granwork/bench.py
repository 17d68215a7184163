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

from .evaluate import evaluate, make_engine
from .material import Material, from_dict
from .model import Model

PUBLISHED_SECONDS = 15.5  # the published pure-Python simulator, one material (STACK.md)


def shared_reference() -> Path | None:
    here = Path(__file__).resolve().parent.parent
    for p in (os.environ.get("GRANWORK_SHARED"), here.parent / "shared", Path.cwd().parent / "shared"):
        if p and (Path(p) / "reference").is_dir():
            return Path(p) / "reference"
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
    """(material, published gains per omega) from shared/reference/reference_gains.json, if present."""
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
    lines.append(f"published simulator: {PUBLISHED_SECONDS} s per material and omega (shared/STACK.md)")
    return "\n".join(lines)
