"""granwork summary: progress, best material, Pareto front (with its knee) and failures of a run."""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from granwork.evolution.afpo import knee, pareto_front
from granwork.errors import InputError
from granwork.measure.objectives import parse_objective
from granwork.evolution.runstore import CHECKPOINT, Run
from granwork.system.model import Model, option
from granwork.system.provenance import model_record
from granwork.measure.score import CASES
from granwork.commands.common import open_run

EXAMPLES = """examples:
  granwork summary runs/single_nand-seed1
  granwork summary runs/polycomputation-seed1 --json > summary.json
  granwork summary runs/single_nand-seed1 --best best.json && granwork evaluate best.json

The knee of a front with several objectives: each objective scaled to [0, 1] over the front
(its best and worst value there), the member nearest the utopia point (0, ..., 0); ties go to
the lower id. With one objective the front is the single best individual."""



def add_parser(sub):
    p = sub.add_parser("summary", help="summarise an evolution run (best material, Pareto front)",
                       description=__doc__, epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", metavar="RUN", help="run folder (or its run.h5)")
    p.add_argument("--json", action="store_true", help="one JSON object")
    p.add_argument("--best", metavar="FILE", help="write the best material (a granwork evaluate file, with the "
                   "run's model and objectives) to FILE")
    p.add_argument("--front", metavar="FILE", help="write the final Pareto front as a batch of materials, each "
                   "with the run's model and objectives, to FILE")
    return p


def _clean(v):
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _flag(key: str, value) -> list[str]:
    if isinstance(value, bool):
        return [option(key) if value else "--no-" + option(key)[2:]]
    return [option(key), "none" if value is None else repr(value) if isinstance(value, float) else str(value)]


def _evaluate_args(run: Run, engine: str, omega: float | None) -> list[str]:
    """Options that make `granwork evaluate` score as the run did even without the file's model."""
    exp = run.experiment
    args = ["--engine", engine]
    args += ["--fidelity", exp.get("fidelity", "published")]  # always: the default may differ
    for key, value in sorted(exp.get("model", {}).items()):
        args += _flag(key, value)
    if omega is not None:
        args += ["--omega", repr(float(omega))]
    return args


def run_model(run: Run) -> Model:
    """The model the run scored with (a run file written before a field existed gets its default)."""
    return Model(**run.model)


def material_file(run: Run, row: int) -> dict:
    """One individual as a material file that re-evaluates to its record: the material, the run's
    model with the engine that scored it, and its objectives (label -> recorded value)."""
    d = run.material(row)
    d["model"] = model_record(run_model(run), run.experiment.get("fidelity"), str(run.ind["engine"][row]))
    d["objectives"] = {lab: _clean(float(v)) for lab, v in zip(run.objectives, run.ind["objectives"][row])}
    return d


def _member(run: Run, row: int) -> dict:
    ind = run.ind
    return {"id": int(ind["id"][row]), "parent": int(ind["parent"][row]), "clade": int(ind["clade"][row]),
            "age": int(ind["age"][row]), "engine": str(ind["engine"][row]),
            "failed": bool(ind["failed"][row]),
            "objectives": {lab: _clean(float(v)) for lab, v in zip(run.objectives, ind["objectives"][row])},
            "gains": {lab: ({c: _clean(float(x)) for c, x in zip(CASES, g)}) for lab, g in
                      zip(run.objectives, ind["gains"][row])},
            "material": material_file(run, row)}


def summarise(run: Run, checkpoint: dict | None = None) -> dict:
    g = run.generations_done
    rows = run.rows(g)
    objs = run.ind["objectives"][rows]
    ids = run.ind["id"][rows]
    front = pareto_front(objs, ids)
    k = len(run.objectives)
    if k == 1:
        best_i = front[0]  # lowest value, ties to the lower id
        knee_i = None
    else:
        knee_i = knee(objs[front])
        best_i = front[knee_i]
    best_row = int(rows[best_i])
    best = _member(run, best_row)
    # The material file: scored at the run's frequency when all objectives share one.
    objectives = [parse_objective(lab) for lab in run.objectives]
    fixed = sorted({o.omega for o in objectives if o.omega is not None})
    material = dict(best["material"])
    per_objective = []
    if "omega" in material or len(fixed) == 1:
        if "omega" not in material:
            material["omega"] = fixed[0]
        per_objective = [{"objective": lab, "args": _evaluate_args(run, best["engine"], None)}
                         for lab in run.objectives]
    else:
        per_objective = [{"objective": o.label, "args": _evaluate_args(run, best["engine"], o.omega)}
                         for o in objectives]
    first = best["objectives"][run.objectives[0]]
    material.update({"id": best["id"], "age": best["age"], "fitness": first,
                     "objectives": best["objectives"], "gains": best["gains"]})
    final_failed = int(run.ind["failed"][rows].sum())
    out = {
        "run": str(run.folder),
        "experiment": run.experiment.get("name"),
        "objectives": run.objectives,
        "generations_done": g,
        "generations_planned": run.experiment.get("generations"),
        "complete": bool(checkpoint.get("complete")) if checkpoint else None,
        "population": run.experiment.get("population"),
        "seed": run.experiment.get("seed"),
        "engine": run.experiment.get("engine"),
        "best_per_generation": [[_clean(float(v)) for v in b] for b in run.best],
        "mean_per_generation": [[_clean(float(v)) for v in b] for b in run.mean],
        "best": {k2: v for k2, v in best.items() if k2 != "material"} | {"generation": g},
        "best_material": material,
        "best_is": "the lowest objective (ties: lower id)" if k == 1 else "the knee of the final Pareto front",
        "evaluate": per_objective,
        "pareto_front": [_member(run, int(rows[i])) | {"knee": knee_i is not None and j == knee_i}
                         for j, i in enumerate(front)],
        "knee": None if knee_i is None else {
            "id": int(ids[front[knee_i]]),
            "definition": "objectives scaled to [0, 1] over the front; the member nearest (0, ..., 0)"},
        "evaluations": int(run.evaluations[-1]),
        "failures": int(run.failures[-1]),
        "cache_hits": int(run.cache_hits[-1]),
        "failed_in_final_population": final_failed,
        "evaluation_seconds": float(np.sum(run.generation_seconds)),
        "granwork_version": run.granwork_version,
        "lammps_version": run.lammps_version,
    }
    return out


def _human(s: dict, out=None) -> None:
    out = out or sys.stdout
    print(f"{s['run']}: {s['experiment']} seed {s['seed']}, population {s['population']}, engine {s['engine']}", file=out)
    state = "complete" if s["complete"] else "in progress or interrupted"
    print(f"  generations {s['generations_done']}/{s['generations_planned']} ({state})", file=out)
    print(f"  evaluations {s['evaluations']}, failed {s['failures']}, cache hits {s['cache_hits']}", file=out)
    b = s["best"]
    vals = "  ".join(f"{lab}={v:.2f}" if v is not None else f"{lab}=?" for lab, v in b["objectives"].items())
    print(f"  best ({s['best_is']}): id {b['id']} age {b['age']} clade {b['clade']} [{b['engine']}]  {vals}", file=out)
    if len(s["objectives"]) > 1:
        print(f"  Pareto front ({len(s['pareto_front'])} members):", file=out)
        for mem in s["pareto_front"]:
            vals = "  ".join(f"{v:.2f}" for v in mem["objectives"].values())
            print(f"    id {mem['id']:>7} age {mem['age']:>4}  {vals}{'   <- knee' if mem['knee'] else ''}", file=out)


def run(args) -> int:
    path = Path(args.run)
    folder = path if path.is_dir() else path.parent
    r = open_run(args.run)
    checkpoint = None
    if (folder / CHECKPOINT).exists():
        try:
            checkpoint = json.loads((folder / CHECKPOINT).read_text())
        except ValueError:
            checkpoint = None
    s = summarise(r, checkpoint)
    front = {"materials": [m["material"] | {"id": m["id"], "age": m["age"], "gains": m["gains"]}
                           for m in s["pareto_front"]]}
    for flag, path, data in (("--best", args.best, s["best_material"]), ("--front", args.front, front)):
        if path:
            try:
                Path(path).write_text(json.dumps(data, indent=1) + "\n")
            except OSError as err:
                raise InputError(flag, f"cannot write {path} ({err.strerror or err})") from None
    if args.json:
        print(json.dumps(s))
    else:
        _human(s)
    return 0
