"""granwork evaluate: the four gains, fitness F and NAND-ness M of a material (or a batch)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


from granwork.errors import InputError
from granwork.evaluation import Evaluation, evaluate, evaluate_simultaneous, evaluation_record, make_engine
from granwork.linear import orbit
from granwork.linear.engine import PREFETCH_BATCH, LinearEngine, prefetch_pairs
from granwork.measure import gains as gains_mod
from granwork.system.drive import full_scene
from granwork.system.state import Run, Trace
from granwork.system.material import from_dict, load_materials, read_json
from granwork.system.model import Model, validate
from granwork.measure.score import CASES
from granwork.commands.common import add_model_options, engine_from_args, model_from_args, positive_float, positive_int

EXAMPLES = """examples:
  granwork evaluate tests/data/single_nand_seed1.json --json
  granwork evaluate best.json --omega 20
  granwork evaluate --batch population.json --json
  granwork render best.json --out inputs/ && (cd inputs && for f in case_*.lmp; do lmp -in $f; done)
  granwork evaluate --from-dumps inputs/
  mpiexec -n 4 granwork evaluate --batch big.json --ranks-per-evaluation 2 --json   # 2 materials at a time"""


def add_parser(sub):
    p = sub.add_parser("evaluate", help="gains, fitness and NAND-ness of materials",
                       description=__doc__, epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("material", nargs="?", help="material JSON (a {\"materials\": [...]} file is a batch)")
    p.add_argument("--batch", metavar="FILE", help="evaluate every material of FILE in one process")
    p.add_argument("--from-dumps", metavar="DIR", help="gains from the dumps of inputs written by `granwork render`")
    p.add_argument("--json", action="store_true", help="one JSON object per material, one per line")
    p.add_argument("--omegas", type=positive_float("--omegas"), nargs="+", metavar="W",
                   help="several drive frequencies (one line per material and omega; one relaxation)")
    p.add_argument("--simultaneous", action="store_true",
                   help="with --omegas: drive all frequencies at once (summed drives, one run per case), "
                        "each gate read at its own frequency")
    p.add_argument("--ranks-per-evaluation", type=positive_int("--ranks-per-evaluation", 1), default=1,
                   metavar="K", help="under mpiexec: groups of K ranks, each evaluating one material with one "
                   "LAMMPS spread over its K ranks (for large lattices); world rank 0 prints")
    add_model_options(p)
    return p


def _print_human(index: int, name: str, rec: dict, out=sys.stdout) -> None:
    label = name or f"material {index}"
    if rec["status"] != "ok":
        print(f"{label}: FAILED ({rec['reason']})  omega={rec['omega']:g}  {rec['seconds']:.3f} s", file=out)
        return
    g = "  ".join(f"G{c}={rec['gains'][c]:.6f}" for c in CASES)
    m = rec["nandness"]
    objectives = "".join(f"  {k}={v:.4g}" for k, v in rec.get("objectives", {}).items())
    print(f"{label}: {g}  F={rec['fitness']:.2f}  M={'inf' if m is None else f'{m:.4g}'}{objectives}  "
          f"omega={rec['omega']:g}  {rec['seconds']:.3f} s", file=out)


def gains_from_dumps(folder: Path) -> tuple[dict, Model, list[float], dict, dict | None]:
    """Gains per omega from a folder written by ``granwork render`` and run with ``lmp``, and the
    linear time-step correction they include (None where the model applies none)."""
    from granwork.md.dumps import read_dump
    from granwork.md.render import dump_file_name
    meta = read_json(folder / "granwork.json")
    try:
        material = from_dict(meta["material"])
        model = Model(**meta["model"])
        omegas = [float(w) for w in meta["omegas"]]
    except (KeyError, TypeError) as err:
        raise InputError(str(folder / "granwork.json"), f"is not a granwork render record ({err})") from None
    # the inputs start their opening copies on orbits of this many harmonics, and the correction
    # must be of the same orbits (records without the field were written with 4)
    harmonics = meta.get("orbit_harmonics", 4)
    if model.orbit_warm_start and harmonics != orbit.START_HARMONICS:
        raise InputError(str(folder / "granwork.json"),
                         f"was rendered with {harmonics} harmonics in the orbit start, this granwork uses "
                         f"{orbit.START_HARMONICS}: render the material again")
    scene = full_scene(omegas)
    traces = []
    for c, w in scene:
        path = folder / dump_file_name(c, w)
        if not path.exists():
            raise InputError(str(path), "is missing: run the case input with lmp first "
                                        f"(cd {folder} && lmp -in {path.name[:-5]}.lmp)")
        _, ids, pos = read_dump(path)
        if pos.shape[0] != model.steps:
            raise InputError(str(path), f"has {pos.shape[0]} snapshots, expected {model.steps}")
        col = {int(a) - 1: j for j, a in enumerate(ids)}
        traces.append(Trace(x=pos[:, col[material.output_index], 0][None, :], discrete=True))
    # the relaxed packing from the same model in numpy (equal to LAMMPS's FIRE to ~1e-14): the
    # ports' prescribed signals and the linear correction are taken about it
    packing = LinearEngine().relax(material, model)
    run = Run(packing, scene, [material.output_index], traces, model)
    raw, corr = gains_mod.gain_parts(material, run, omegas)
    correction = {w: c[:, 0] for w, c in corr.items()} if corr else None
    gains = {w: g[:, 0] + (correction[w] if correction else 0.0) for w, g in raw.items()}
    return gains, model, omegas, meta, correction


def run(args) -> int:
    if args.from_dumps:
        gains, model, omegas, _, correction = gains_from_dumps(Path(args.from_dumps))
        for w in omegas:
            ev = Evaluation("ok", None, {w: gains[w]}, correction={w: correction[w]} if correction else None)
            rec = evaluation_record(ev, w, model.rounding)
            print(json.dumps(rec)) if args.json else _print_human(0, args.from_dumps, rec)
        return 0
    source = args.batch or args.material
    if not source:
        raise InputError("MATERIAL", "give a material file, --batch FILE or --from-dumps DIR")
    if args.batch and args.material:
        raise InputError("--batch", "give either MATERIAL or --batch FILE, not both")
    materials, _ = load_materials(source)
    # Every material is checked before the first simulation, so bad input costs nothing.
    if args.omegas and args.omega:
        raise InputError("--omegas", "give either --omega W or --omegas W1 W2 ..., not both")
    if args.simultaneous and len(set(args.omegas or [])) < 2:
        raise InputError("--simultaneous", "needs at least two different frequencies in --omegas")
    plan = []
    for m in materials:  # each with its own model: flags > the material file's model > defaults
        model = model_from_args(args, m)
        scoring = m.scoring
        if args.omegas:
            ws = list(dict.fromkeys(args.omegas))
        elif args.omega:
            ws = [args.omega]
        elif scoring is not None and scoring.objectives:  # all at once, as the run scored them
            ws = scoring.omegas(m.omega, model.omega)
        else:
            ws = [m.omega or model.omega]
        validate(model, m.lattice, ws)
        plan.append((m, model, ws, engine_from_args(args, m)))
    if args.ranks_per_evaluation > 1:
        return _run_groups(args, plan)
    engines = {}
    status = 0
    for i, (m, model, ws, engine_name) in enumerate(plan):
        engine = engines.setdefault(engine_name, make_engine(engine_name))
        if i % PREFETCH_BATCH == 0 and len(plan) > 1 and hasattr(engine, "prefetch"):
            prefetch_pairs(engine, [(mi, mod, ws_) for mi, mod, ws_, name in plan[i:i + PREFETCH_BATCH]
                                    if name == engine_name])
        recs, ok = _records(args, m, model, ws, engine)
        _print(args, i, m, recs)
        if not ok:
            status = 1
    return status


def objective_values(ev: Evaluation, m, model: Model, omega: float) -> dict:
    """The material's own objectives measured at ``omega`` (label -> value), scored as a run
    scores them (granwork.measure.objectives.score); a failed evaluation scores WORST."""
    from granwork.measure.objectives import score
    mine = [o for o in m.scoring.objectives if o.drive(m.omega, model.omega) == omega]
    values, _ = score(mine, ev.gains if ev.ok else None, m.omega, model.omega, model.rounding)
    return {o.label: float(v) for o, v in zip(mine, values)}


def _records(args, m, model, ws, engine) -> tuple[list[dict], bool]:
    """The JSON records of one material (one per omega) and whether it evaluated."""
    ev = evaluate_simultaneous(m, model, ws, engine) if args.simultaneous else evaluate(m, model, ws, engine=engine)
    recs = []
    for w in ws:
        rec = evaluation_record(ev, w, model.rounding)
        if args.simultaneous:
            rec["simultaneous"] = True
        if m.scoring is not None and m.scoring.objectives:
            rec["objectives"] = objective_values(ev, m, model, w)
        recs.append(rec)
    return recs, ev.ok


def _print(args, index: int, m, recs) -> None:
    for rec in recs:
        print(json.dumps(rec), flush=True) if args.json else _print_human(index, m.name, rec)


def _run_groups(args, plan) -> int:
    """``--ranks-per-evaluation K``: as many materials at a time as there are groups of K ranks,
    printed by world rank 0 in input order."""
    from granwork.evolution.parallel import group_map, split_world
    groups = split_world(args.ranks_per_evaluation)
    status = 0
    for start in range(0, len(plan), groups.count):
        batch = plan[start:start + groups.count]
        out = group_map(groups, batch, lambda item, g: _records(args, *item[:3], g.engine(item[3]))[0])
        if out is None:
            continue
        for i, recs in enumerate(out, start=start):
            _print(args, i, plan[i][0], recs)
            status |= any(rec["status"] != "ok" for rec in recs)
    return int(status)
