"""granwork polish: local minimax optimisation of a material's gates with exact linear gradients,
corrected and checked by MD every round (granwork.design.polish). Prints MD's scores first."""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from granwork.analysis.common import jsonable, write_json
from granwork.errors import InputError
from granwork.system.material import load_materials
from granwork.system.model import validate
from granwork.measure.objectives import Objective, parse_objectives
from granwork.design.polish import polish
from granwork.commands.common import add_model_options, model_from_args, positive_float, positive_int

EXAMPLES = """examples:
  granwork polish tests/data/single_nand_seed1.json --json
  granwork polish tests/data/single_nand_seed1.json --local --json
  granwork polish best.json --objectives nand@10,nand@20 --grid 0.1 --out polished.json
  granwork polish best.json --objectives nand@10,nand@20 --starts 4 --seed 1 --grid 0.1
  granwork polish best.json --robust 0.05 --samples 8 --max-seconds 300
  granwork polish best.json --objectives nand@10,nand@20 --starts 4 --seed 1 --plot convergence.png
  granwork polish best.json --objectives nand@10,nand@20 --ports 3 --seed 1 --grid 0.1 --json

--out writes the continuous result (with --grid: a {"materials": [continuous, grid]} batch), each
with its MD fitness (the worst objective's published F) and the objective labels."""


# independent chains of the multistart search (multistart.polish_multistart ``chains``): untuned seeds
# 20-29, polycomputation from the published seed-1 best, --max-seconds 120, load 1.4-3.1: MD F <= 0.05
# on 3 of 10 with 2 chains against 0 of 10 with one (mean worst error 0.075 against 0.118;
# docs/studies/polish_corner/README.md, 2026-12-22)
CHAINS = 2
MAX_CHAINS = 64


def _cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def add_parser(sub):
    p = sub.add_parser("polish", help="gradient polish of a material's gates, checked by MD",
                       description=__doc__, epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("material", metavar="MATERIAL", help="material JSON (from a batch, --index picks one)")
    p.add_argument("--index", type=positive_int("--index", 0), default=0,
                   help="which material of a {\"materials\": [...]} file (default 0, the first)")
    p.add_argument("--objectives", default="nand",
                   help="comma-separated GATE@OMEGA list as in evolve (default: nand at the material's omega)")
    p.add_argument("--grid", type=positive_float("--grid"), metavar="STEP",
                   help="then a grid-aware search on this stiffness grid (the published genome: 0.1)")
    p.add_argument("--rounds", type=positive_int("--rounds"), default=12,
                   help="MD-checked rounds of the continuous polish (default 12)")
    p.add_argument("--local", action="store_true",
                   help="one local descent from the material alone (granwork.design.polish: MD-corrected "
                        "SLSQP rounds, seconds) instead of the multistart search (the default)")
    p.add_argument("--iterations", type=positive_int("--iterations"),
                   help="with --local: SLSQP iterations per round, between MD refreshes of the offset (default 8)")
    ms = p.add_argument_group("escaping corners (granwork.design.multistart, the default search)")
    ms.add_argument("--starts", type=positive_int("--starts"),
                    help="linear descents from the material and STARTS-1 random stiffness sets (default 4)")
    ms.add_argument("--hops", type=positive_int("--hops", 0),
                    help="perturbed restarts of the best MD-confirmed point (default 200; time-bounded)")
    ms.add_argument("--perturb", type=positive_float("--perturb"), metavar="SIGMA",
                    help="scale of a restart's perturbation of every stiffness (default 1.0)")
    ms.add_argument("--seed", type=positive_int("--seed", 0), help="draws the starts, restarts, samples (default 0)")
    ms.add_argument("--robust", type=positive_float("--robust"), metavar="SIGMA",
                    help="minimise the mean worst gain error under stiffness errors N(0, SIGMA)")
    ms.add_argument("--samples", type=positive_int("--samples"),
                    help="perturbation samples of --robust (default 8, fixed by --seed)")
    ms.add_argument("--max-seconds", type=positive_float("--max-seconds"),
                    help="wall-clock bound of the whole polish (default 120)")
    ms.add_argument("--ports", type=positive_int("--ports"), metavar="N",
                    help="also move the input ports: the material's own pair and the N-1 best of a linear "
                         "screen of every other pair (granwork.design.ports), each polished; MD picks")
    ms.add_argument("--guard", action="store_true",
                    help="descend on the worst gain error plus the predicted contact opening beyond 0.02 "
                         "(multistart.opening_penalty; measured worse here: it forbids designs MD confirms)")
    ms.add_argument("--abandon", action="store_true",
                    help="give up a restart still above twice the best value after 8 SLP iterations "
                         "(the restarts in about 0.6 of the time; measured no better in F)")
    ms.add_argument("--least-squares", type=positive_int("--least-squares", 0), metavar="N",
                    help="start every descent with N bounded Gauss-Newton evaluations on the sum of squared "
                         "gain errors (multistart.least_squares_stage; default 0: none; measured no better, docs/history/gradient_design.md)")
    ms.add_argument("--stall", type=positive_int("--stall", 0), metavar="N",
                    help="restart the hop chain from a new random start after N hops without an MD-confirmed "
                         "gain of 0.002 (the best so far is kept; default 0: one chain; measured no better, docs/history/gradient_design.md)")
    ms.add_argument("--untie", action="store_true",
                    help="give disk i the bounds [1 + i 1e-6, 10 - i 1e-6] in the search, so no two disks become "
                         "exactly equal at a bound (published mixing: equal touching disks jump the contact stiffness)")
    ms.add_argument("--hop-kind", choices=("perturb", "redraw", "split"),
                    help="every second hop redraws 2-8 stiffnesses (redraw) or at most half of the disks tied at "
                         "10 (split) instead of perturbing all (default perturb; measured no better yet, docs/history/gradient_design.md)")
    ms.add_argument("--chains", type=positive_int("--chains", 1, MAX_CHAINS),
                    help="independent chains of starts and hops run at once (the first in this process, each other "
                         "in a process of its own), each with the whole work and time bound; the best is refined "
                         f"(default {CHAINS} where there are as many cores, else 1; 1 under mpiexec; at most {MAX_CHAINS})")
    p.add_argument("--out", metavar="FILE", help="write the polished material JSON")
    p.add_argument("--json", action="store_true", help="one JSON object: before and after, MD first")
    p.add_argument("--plot", metavar="FILE",
                   help="write the convergence figure (worst gain error against iterations, linear and MD; PNG or PDF)")
    add_model_options(p)
    return p


def _material(args):
    materials, batch = load_materials(args.material)
    if args.index >= len(materials):
        raise InputError("--index", f"must be below the {len(materials)} material(s) of {args.material}, "
                                    f"got {args.index}")
    return materials[args.index]


def _summary(res, labels) -> dict:
    out = {}
    for engine in ("md", "linear"):  # MD first: it is the result
        rec = {"before": res.before[engine].to_dict(labels), "after": res.after[engine].to_dict(labels)}
        if res.grid:
            rec["grid_rounded"] = res.grid["rounded"][engine].to_dict(labels)
            rec["grid"] = res.grid["after"][engine].to_dict(labels)
        out[engine] = rec
    out["material"] = res.material.to_dict()
    if res.grid:
        out["grid_step"] = res.grid["step"]
        out["grid_material"] = res.grid["material"].to_dict()
    out.update(seconds=round(res.seconds, 3), md_runs=res.md_runs, linear_runs=res.linear_runs,
               history=res.history)
    return out


def _print_human(summary: dict, labels, out=sys.stdout) -> None:
    keys = ["before", "after"] + (["grid_rounded", "grid"] if "grid" in summary["md"] else [])
    for engine in ("md", "linear"):
        for key in keys:
            s = summary[engine][key]
            if s["status"] != "ok":
                print(f"{engine:6s} {key:12s} FAILED", file=out)
                continue
            per = "  ".join(f"{lab}: F={s['objectives'][lab]['F']:.2f} ({s['objectives'][lab]['minimax']:.4f})"
                            for lab in labels)
            print(f"{engine:6s} {key:12s} F={s['F']:.2f}  {per}", file=out)
    if "ports" in summary:
        pr = summary["ports"]
        tried = ", ".join(f"({a}, {b}) F={row['md_F']:.2f}" for row in pr["polished"] for a, b in [row["pair"]])
        print(f"ports  screened {len(pr['screen'])} pairs in {pr['screen_seconds']:.1f} s; polished {tried}; "
              f"winner ({pr['winner'][0]}, {pr['winner'][1]})", file=out)
    if len(summary.get("chains") or []) > 1:
        print("chains " + ", ".join(f"{c['chain']}: {c['failed']}" if "failed" in c else
                                    f"{c['chain']}: F={c['best_F']:.2f} ({c['best']:.4f}) after {c['descents']} descents"
                                    for c in summary["chains"]), file=out)
    print(f"{summary['seconds']:.1f} s, {summary['md_runs']} MD and {summary['linear_runs']} linear evaluations",
          file=out)


def run(args) -> int:
    if args.engine != "lammps":
        raise InputError("--engine", "polish checks every round with MD: only lammps is allowed (the linear "
                                     "engine is what it optimises)")
    m = _material(args)
    model = model_from_args(args, m)  # flags > the material file's model > defaults
    # a spec without @OMEGA is the material's drive frequency: name it (nand -> nand@10)
    objectives = tuple(Objective(o.gate, o.drive(m.omega, model.omega))
                       for o in parse_objectives(args.objectives, "--objectives"))
    if len(set(objectives)) < len(objectives):
        raise InputError("--objectives", "lists one gate twice at the same frequency")
    omegas = list(dict.fromkeys(o.omega for o in objectives))
    validate(model, m.lattice, omegas)
    if args.grid is not None and not 1e-3 <= args.grid <= 9:
        raise InputError("--grid", f"must be a step in [0.001, 9], got {args.grid!r}")
    if args.out:
        out = Path(args.out)
        if out.is_dir() or not out.parent.is_dir():
            raise InputError("--out", f"{out}: must be a file in an existing folder")
    if args.plot:
        plot = Path(args.plot)
        if plot.suffix not in (".png", ".pdf") or not plot.parent.is_dir():
            raise InputError("--plot", f"{plot}: must be a .png or .pdf file in an existing folder")
    labels = [o.label for o in objectives]
    extra = {"starts": args.starts, "hops": args.hops, "perturb": args.perturb, "seed": args.seed,
             "robust": args.robust, "samples": args.samples, "max_seconds": args.max_seconds,
             "guard": True if args.guard else None, "abandon": True if args.abandon else None,
             "least_squares": args.least_squares, "stall": args.stall,
             "untie": True if args.untie else None, "hop_kind": args.hop_kind,
             "chains": args.chains}
    given = {key: v for key, v in extra.items() if v is not None}
    if args.local and (given or args.ports is not None):
        flag = "--ports" if args.ports is not None else "--" + next(iter(given)).replace("_", "-")
        raise InputError(flag, "is an option of the multistart search: leave out --local")
    if args.iterations is not None and not args.local:
        raise InputError("--iterations", "is the SLSQP iterations of --local: give --local too")
    from granwork.evolution.parallel import launched_by_mpi
    if launched_by_mpi():
        # a chain's spawned process inherits the MPI job's environment and dies in MPI_Init
        if (args.chains or 1) > 1:
            raise InputError("--chains", f"must be 1 under mpiexec (each further chain is a process of its own; "
                                         f"run granwork polish without mpiexec), got {args.chains}")
        given["chains"] = 1
    # the multistart's (and the port search's) default here, not the library's; a chain a core at most
    # (on one core a second chain would halve the first's share of the time bound)
    given.setdefault("chains", min(CHAINS, _cores()))
    if args.samples is not None and args.robust is None:
        raise InputError("--samples", "is the sample count of --robust: give --robust SIGMA too")
    if args.ports is not None:
        from granwork.design import ports
        phase = m.phase if m.phase is not None else model.phase
        most = len(ports.candidate_pairs(m, ports.symmetric_inputs(objectives, phase)))
        if args.ports > most:
            raise InputError("--ports", f"must be in [1, {most}] (the material's pair and the other candidate "
                                        f"pairs), got {args.ports}")
        res = ports.polish_ports(m, model, objectives, args.ports, rounds=args.rounds, grid=args.grid, **given)
    elif args.local:
        res = polish(m, model, objectives, rounds=args.rounds, steps=args.iterations or 8, grid=args.grid)
    else:
        from granwork.design.multistart import polish_multistart
        res = polish_multistart(m, model, objectives, rounds=args.rounds, grid=args.grid, **given)
    summary = _summary(res, labels)
    for key in ("improvements", "trace", "robust", "ports", "chains"):
        if hasattr(res, key):
            summary[key] = getattr(res, key)
    if args.out:
        from granwork.system.provenance import model_record
        fidelity = getattr(m.scoring, "fidelity", None) or getattr(args, "fidelity", None)
        record = model_record(model, fidelity, "lammps")  # what MD scored it with: evaluate reproduces it

        def entry(material, score, name):
            return material.to_dict() | {"fitness": score.key[0] if score.gains is not None else None,
                                         "model": record, "objectives": labels, "origin": "granwork polish",
                                         "name": name}
        main = entry(res.material, res.after["md"], "continuous")
        if res.grid:
            data = {"materials": [main, entry(res.grid["material"], res.grid["after"]["md"],
                                              f"grid {res.grid['step']:g}")]}
        else:
            data = main
        write_json(Path(args.out), data)
    if args.plot:
        from granwork.figures import design as fig_design
        fig_design.save(fig_design.polish_convergence(summary, f"{Path(args.material).stem}: {', '.join(labels)}"),
                        args.plot)
    if args.json:
        print(json.dumps(summary, default=jsonable))
    else:
        _print_human(summary, labels)
    return 0 if res.after["md"].gains is not None else 1
