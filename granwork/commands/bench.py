"""granwork bench: time per material evaluation against error (speed), and the accuracy study."""
from __future__ import annotations

import argparse
import json

from granwork.bench import speed as bench
from granwork.commands.common import add_model_options, model_from_args, positive_int, positive_float

EXAMPLES = """examples:
  granwork bench speed                       # 50 materials, default fidelity, both engines
  granwork bench accuracy                    # run time against error, 10 materials (about 10 min)
  granwork bench accuracy --materials 3 --omegas 10
  granwork bench scale                       # time against N = 30 ... 1600, both engines
  granwork bench scale --engine lammps        # one engine
  granwork bench memory --materials 1000     # resident memory of one process over a long batch
  granwork bench loop                        # the evolution master's time per generation (no physics)
  granwork bench loop --populations 50 2000 --objectives 2 --fill objectives
  granwork bench loop --populations 50 --objectives 1 --versus-batch 200 --repeats 3
  granwork bench speed --materials 100 --omegas 10 20
  granwork bench speed --engine lammps --json
  mpiexec -n 2 granwork bench ranks --side 100 --fidelity published   # K ranks against 1, one material"""


def add_parser(sub):
    p = sub.add_parser("bench", help="benchmarks: speed (time per material) and accuracy",
                       description=__doc__, epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("what", choices=["speed", "accuracy", "scale", "memory", "loop", "ranks"], help="which benchmark")
    p.add_argument("--materials", type=positive_int("--materials", 2), default=None,
                   help="materials (published ones first, then random; default 50 for speed, 10 for accuracy)")
    p.add_argument("--omegas", type=positive_float("--omegas"), nargs="+", default=None,
                   help="drive frequencies (default 10; accuracy: 10 20)")
    p.add_argument("--seed", type=int, default=0)
    lp = p.add_argument_group("loop (the master's time per generation, synthetic evaluations)")
    lp.add_argument("--populations", type=positive_int("--populations", 2), nargs="+", default=None,
                    help=f"population sizes (default {' '.join(map(str, bench.LOOP_POPULATIONS))})")
    lp.add_argument("--objectives", type=positive_int("--objectives", 1), nargs="+", default=None,
                    choices=range(1, 4), metavar="K", help="numbers of objectives, 1 to 3 (default 1 2 3)")
    lp.add_argument("--generations", type=positive_int("--generations", 2), default=20,
                    help="generations timed per configuration (default 20)")
    lp.add_argument("--fitness", choices=["rounded", "tiebreak", "unrounded"], default="rounded",
                    help="[selection] fitness (default rounded)")
    lp.add_argument("--fill", choices=["fronts", "objectives"], default="fronts",
                    help="[selection] fill (default fronts)")
    lp.add_argument("--versus-batch", type=positive_int("--versus-batch", 1), nargs="?", const=200, default=None,
                    metavar="GENERATIONS",
                    help="also time a linear single_nand run, population 50, of GENERATIONS generations "
                         "(default 200) against its evaluations as one batch in one process (about a minute)")
    lp.add_argument("--repeats", type=positive_int("--repeats", 1), default=1,
                    help="--versus-batch: runs and batches timed (the median ratio is printed; default 1)")
    rk = p.add_argument_group("ranks (under mpiexec: one evaluation on every rank against one rank)")
    rk.add_argument("--side", type=positive_int("--side", 3), default=20,
                    help="the random material's lattice is SIDE x SIDE (default 20)")
    p.add_argument("--json", action="store_true")
    add_model_options(p, omega=False)
    p.set_defaults(engine=None)
    return p


def run_accuracy(args) -> int:
    import sys
    import numpy as np
    from granwork.bench import accuracy
    ref = [m for m, _ in bench.reference_materials()]
    shared = ref[:: max(1, len(ref) // max(1, args.materials // 2))][: (args.materials + 1) // 2]
    mats = shared + bench.random_materials(args.materials - len(shared), np.random.default_rng(args.seed))
    rows, info, truths = accuracy.study(mats, args.omegas,
                                        progress=lambda s: print(f"  {s}", file=sys.stderr, flush=True))
    preset_rows = accuracy.presets(mats, args.omegas, truths, info)
    if args.json:
        for r in info + preset_rows + rows:
            print(json.dumps(r))
        return 0
    print(f"worst gain error against truth (second-order, D/640, 40 time units, projection) over "
          f"{len(mats)} materials ({len(shared)} published, {len(mats) - len(shared)} random), omegas "
          f"{', '.join(f'{w:g}' for w in args.omegas)}; error = |G - G_truth| / max(G_truth, 0.1)")
    print("time: relaxation + the configuration's steps at the per-step cost measured on its trajectory")
    nl = [i["material"] for i in info if not i["linear_regime"]]
    print(f"linear regime (linear engine within 1% of truth): {len(info) - len(nl)} materials; "
          f"contacts opening (apart): {nl or 'none'} "
          f"(linear off by {', '.join(format(i['linear_vs_truth'], '.1e') for i in info if not i['linear_regime'])})")
    print("truth's own uncertainty (transient its windows leave): worst "
          f"{max(i['truth_uncertainty'] for i in info):.1e}; run longer: "
          f"{[(i['material'], i['truth_time']) for i in info if i['truth_time'] > accuracy.TRUTH_TIME] or 'none'}; "
          f"NOT settled (scored against anyway): {[i['material'] for i in info if not i['truth_settled']] or 'none'}\n")
    print("the presets as users run them (measured: median time of one material at one omega):")
    print(accuracy.format_presets(preset_rows))
    print("\nPareto front of the study (no faster configuration is as accurate in the linear regime):")
    print(accuracy.format_rows(rows, only_front=True))
    print("\nall configurations:")
    print(accuracy.format_rows(rows))
    return 0


def run(args) -> int:
    if args.materials is None:
        args.materials = 10 if args.what == "accuracy" else 50
    if args.omegas is None:
        args.omegas = [10.0, 20.0] if args.what == "accuracy" else [10.0]
    if args.what in ("speed", "memory"):  # random materials on the 5 x 6 lattice: refuse what they cannot run
        from granwork.system.geometry import Lattice
        from granwork.system.model import validate
        validate(model_from_args(args), Lattice(5, 6), args.omegas)
    if args.what == "accuracy":
        return run_accuracy(args)
    if args.what == "scale":
        return run_scale(args)
    if args.what == "loop":
        return run_loop(args)
    if args.what == "ranks":
        return run_ranks(args)
    if args.what == "memory":
        rows = bench.memory(model_from_args(args), args.engine or "lammps", args.materials, args.omegas, args.seed)
        for r in rows:
            print(json.dumps(r) if args.json else
                  f"after {r['materials']:5d} materials: resident {r['rss_mb']:7.1f} MB, peak {r['peak_rss_mb']:7.1f} MB"
                  f" ({r['failed']} failed)")
        return 0
    model = model_from_args(args)
    engines = [args.engine] if args.engine else ["lammps", "linear"]
    rows = [bench.speed(model, e, args.materials, args.omegas, args.seed) for e in engines]
    if "linear" in engines:  # what an evolution feeds the linear engine: a mutation chain
        rows.append(bench.speed(model, "linear", args.materials, args.omegas, args.seed, in_evolution=True))
        rows.append(bench.speed(model, "linear", args.materials, args.omegas, args.seed, in_evolution=True,
                                generation=50))  # a loop handing the engine a generation (prefetch)
    if args.json:
        for r in rows:
            print(json.dumps(r))
    else:
        print(f"time per material evaluation (relaxation + 4 cases per omega), fidelity {args.fidelity}")
        print(bench.format_speed(rows))
    return 0


def run_scale(args) -> int:
    engines = [args.engine] if args.engine else ["lammps", "linear"]
    rows = bench.scale(model_from_args(args), args.omegas, args.seed, engines=engines)
    if args.json:
        for r in rows:
            print(json.dumps(r))
        return 0
    print(bench.format_scale(rows))
    return 0


def run_ranks(args) -> int:
    from mpi4py import MPI
    from granwork.bench import ranks
    rows = ranks.compare(model_from_args(args), args.side, args.omegas[0], args.seed, MPI.COMM_WORLD)
    if MPI.COMM_WORLD.Get_rank() != 0:
        return 0
    if args.json:
        for r in rows:
            print(json.dumps(r))
        return 0
    print(f"one {args.side} x {args.side} material (seed {args.seed}) on {rows[0]['ranks']} ranks against 1 rank, "
          f"omega {args.omegas[0]:g}")
    print("relax_newton  max |dx| packing  gain error |dG|/max(G,0.1)  relative |dG/G|  s (K ranks)  s (1 rank)")
    for r in rows:
        print(f"{str(r['relax_newton']):>12}  {r['position_difference']:16.2e}  {r['gain_error']:27.2e}  "
              f"{r['gain_relative']:15.2e}  {r['seconds_ranks']:11.1f}  {r['seconds_one']:10.1f}")
    return 0


def run_loop(args) -> int:
    rows = bench.loop(tuple(args.populations or bench.LOOP_POPULATIONS),
                      tuple(args.objectives or bench.LOOP_OBJECTIVES), args.generations, args.seed,
                      args.fitness, args.fill)
    versus = [bench.run_vs_batch(args.versus_batch) for _ in range(args.repeats)] if args.versus_batch else []
    if args.json:
        for r in rows + versus:
            print(json.dumps(r))
        return 0
    print("the evolution master's time per generation: mutation, selection, scoring, journal, run.h5, checkpoint")
    print(bench.format_loop(rows))
    if versus:
        print()
        print(bench.format_run_vs_batch(versus))
    return 0
