"""granwork evolve: AFPO for a NAND gate or for polycomputation; laptop or cluster; resumable."""
from __future__ import annotations

import argparse
import importlib.util
import shutil
import signal
import socket
import sys
from pathlib import Path

from granwork.errors import InputError
from granwork.evolution.experiment import DEFAULT_EXPERIMENT, ENGINES, SELECTION_FILLS, SELECTION_FITNESS, builtin, load, locate, with_overrides
from granwork.evolution.experiment import from_dict as experiment_from_dict
from granwork.system.model import DEFAULT_FIDELITY, FIDELITIES, SPECS
from granwork.system.material import from_dict as material_from_dict
from granwork.evolution.runstore import CHECKPOINT, JOURNAL, LOCK, LOG, RESULTS, ResumeError, RunFolder, RunLocked, probe_write
from granwork.commands.common import add_model_fields, positive_float, positive_int

EXAMPLES = """examples:
  granwork evolve                                   # experiments/single_nand_gradient.toml: runs/single_nand_gradient-seed1
  granwork evolve experiments/polycomputation.toml --seed 3 --workers 2
  granwork evolve --objectives nand@10,xor@20 --population 30 --generations 100 --engine linear
  granwork evolve --evolve omega,phase --objectives nand --engine linear --out runs/free-drive
  mpiexec -n 8 granwork evolve experiments/polycomputation.toml   # rank 0 master, 7 workers
  mpiexec -n 8 granwork evolve big.toml --ranks-per-evaluation 4  # 2 groups of 4 ranks, one LAMMPS each
  granwork evolve --resume runs/single_nand-seed1                   # after a kill or Ctrl-C
  granwork evolve --resume runs/single_nand-seed1 --generations 1000 # extend a finished run

Ctrl-C (or SIGTERM) keeps the last completed generation and exits with status 130 (143)."""

# CLI option -> (table, key) of the experiment
_TOP = {"name": "name", "description": "description", "seed": "seed", "population": "population",
        "generations": "generations", "objectives": "objectives", "engine": "engine", "fidelity": "fidelity", "workers": "workers"}
_LATTICE = ("rows", "cols", "source", "output")
_MODEL = tuple(SPECS)  # every Model field has its option (commands.common.add_model_fields)
_SELECTION = {"selection_fitness": "fitness", "selection_fill": "fill",
              "selection_max_error_estimate": "max_error_estimate"}
_POLISH = {f"polish_{k}": k for k in ("every", "which", "count", "iterations", "hops", "grid",
                                                   "final", "final_seconds", "final_starts", "final_hops",
                                                   "ports", "final_ports", "guard", "search", "search_hops",
                                                   "search_seconds")}
_GENES = ("evolve", "omega_range", "omega_sigma", "phase_sigma")
_RESUMABLE = ("generations", "workers")


def add_parser(sub):
    p = sub.add_parser("evolve", help="evolve materials with AFPO (resumable, parallel)",
                       description=__doc__, epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("experiment", nargs="?", help=f"experiment TOML (default experiments/{DEFAULT_EXPERIMENT}.toml)")
    p.add_argument("--resume", metavar="RUN", help="continue the run in folder RUN from its last checkpoint")
    p.add_argument("--out", metavar="DIR", help="run folder (default runs/<name>-seed<seed>)")
    p.add_argument("--name", help="experiment name (names the default run folder)")
    p.add_argument("--description", help="free text recorded with the run")
    p.add_argument("--seed", type=positive_int("--seed", 0), help="random seed")
    p.add_argument("--population", type=positive_int("--population", 2), help="population size")
    p.add_argument("--generations", type=positive_int("--generations", 1),
                   help="AFPO generations after the random initial population")
    p.add_argument("--objectives", metavar="LIST", help="GATE@OMEGA,... e.g. nand@10,nand@20 (gates: "
                   "nand and or nor xor xnor; a GATE alone is scored at the evolved omega)")
    p.add_argument("--workers", type=positive_int("--workers", 1),
                   help="local worker processes (under mpiexec the MPI ranks are the workers)")
    p.add_argument("--ranks-per-evaluation", type=positive_int("--ranks-per-evaluation", 1), default=1,
                   metavar="K", help="under mpiexec: groups of K ranks, each running one LAMMPS spread over its "
                   "K ranks (large lattices); rank 0's group evaluates too and rank 0 alone writes")
    p.add_argument("--quiet", action="store_true", help="no progress line (the log still gets one)")
    g = p.add_argument_group("genome")
    g.add_argument("--rows", type=positive_int("--rows", 2), help="lattice rows (default 5)")
    g.add_argument("--cols", type=positive_int("--cols", 3), help="lattice columns (default 6)")
    g.add_argument("--source", type=positive_int("--source", 0), help="source particle (default the lattice's)")
    g.add_argument("--output", type=positive_int("--output", 0), help="output particle (default the lattice's)")
    g.add_argument("--evolve", metavar="GENES", help="extra evolved genes, comma-separated: omega, phase, output")
    g.add_argument("--omega-range", metavar="LO,HI", help="range of an evolved omega (default 1,54)")
    g.add_argument("--omega-sigma", type=positive_float("--omega-sigma"),
                   help="mutation step of an evolved omega (default 1)")
    g.add_argument("--phase-sigma", type=positive_float("--phase-sigma"),
                   help="mutation step of an evolved phase, radians (default pi/8)")
    m = p.add_argument_group("model")
    m.add_argument("--engine", choices=ENGINES, help="lammps (MD, default), linear (frequency domain) or "
                   "auto (linear screens, MD confirms each generation's best and the final front)")
    m.add_argument("--fidelity", choices=list(FIDELITIES), help="preset of numerical settings (default: the "
                   f"experiment's; an experiment without one: {DEFAULT_FIDELITY})")
    add_model_fields(m)  # one option per Model field: the experiment's [model] keys
    s = p.add_argument_group("selection")
    s.add_argument("--selection-fitness", choices=SELECTION_FITNESS,
                   help="[selection] fitness: what AFPO's selection compares (default rounded, the published)")
    s.add_argument("--selection-fill", choices=SELECTION_FILLS,
                   help="[selection] fill: how the population is refilled (default fronts)")
    s.add_argument("--selection-max-error-estimate", type=float, metavar="E",
                   help="[selection] max_error_estimate: refuse candidates whose error estimate is above E")
    g = p.add_argument_group("memetic polish ([polish] table, granwork.evolution.memetic)")
    for opt, kind, text in (("every", int, "polish in every EVERY-th generation"),
                            ("which", str, "clades (best of each of the COUNT best clades) or best"),
                            ("count", int, "members polished per polish generation"),
                            ("iterations", int, "SLP iterations per polish descent"),
                            ("hops", int, "perturbed restarts per polish"),
                            ("grid", float, "stiffness grid of the written-back genome (0: continuous)"),
                            ("final", int, "members given the MD-checked multistart polish in the last generation"),
                            ("final-seconds", float, "time bound of each final polish"),
                            ("final-starts", int, "descents per final polish (the member and random sets)"),
                            ("final-hops", int, "perturbed restarts per final polish"),
                            ("ports", int, "input pairs per polish: the member's and PORTS-1 screened others"),
                            ("final-ports", int, "input pairs per final polish: the member's and the best of a screen"),
                            ("search", int, "last generation: guarded port search at the best member's pair and "
                                            "the SEARCH best pairs of a screen"),
                            ("search-hops", int, "perturbed restarts per port-search polish"),
                            ("search-seconds", float, "time bound of the port search (screen included)")):
        g.add_argument(f"--polish-{opt}", type=kind, help=f"[polish] {opt}: {text}")
    g.add_argument("--polish-guard", action=argparse.BooleanOptionalAction, default=None,
                   help="[polish] guard: the linear polishes penalise predicted contact opening")
    return p


def _evolve_genes(args) -> dict:
    out = {}
    if args.evolve is not None:
        genes = [g.strip() for g in args.evolve.split(",") if g.strip()]
        for gname in genes:
            if gname not in ("omega", "phase", "output"):
                raise InputError("--evolve", f"{gname!r}: genes are omega, phase, output")
        for gname in ("omega", "phase", "output"):
            out[gname] = gname in genes
    if args.omega_range is not None:
        try:
            lo, hi = (float(v) for v in args.omega_range.replace(":", ",").split(","))
        except ValueError:
            raise InputError("--omega-range", f"must be LO,HI, got {args.omega_range!r}") from None
        out["omega_range"] = [lo, hi]
    for key in ("omega_sigma", "phase_sigma"):
        if getattr(args, key) is not None:
            out[key] = getattr(args, key)
    return out


def _given(args) -> list[str]:
    names = list(_TOP) + list(_LATTICE) + list(_MODEL) + list(_SELECTION) + list(_GENES) + list(_POLISH)
    return [n for n in names if getattr(args, n, None) is not None]


def _experiment(args):
    if args.experiment:
        exp = load(locate(args.experiment))
    else:
        exp = load(builtin(DEFAULT_EXPERIMENT))
    top = {key: getattr(args, opt) for opt, key in _TOP.items()}
    if args.objectives is not None:
        top["objectives"] = args.objectives
    lattice = {k: getattr(args, k) for k in _LATTICE}
    model = {k: getattr(args, k) for k in _MODEL}
    selection = {key: getattr(args, opt) for opt, key in _SELECTION.items()}
    polish = {key: getattr(args, opt) for opt, key in _POLISH.items()}
    try:
        return with_overrides(exp, top, lattice, _evolve_genes(args), model, selection, polish)
    except InputError as err:  # name the option rather than the key where one was given
        table, _, key = err.field.rpartition(".")
        opt = f"{table.rpartition('.')[2]}_{key}" if table.endswith(("selection", "polish")) else key
        if getattr(args, opt, None) is not None and not key.startswith("--"):
            raise InputError(f"--{opt.replace('_', '-')}", str(err).split(": ", 1)[1]) from None
        raise


_OWN_FILES = frozenset({CHECKPOINT, JOURNAL, RESULTS, LOG, LOCK, CHECKPOINT + ".tmp", RESULTS + ".tmp",
                        ".write-test"})


def _lock(folder: RunFolder) -> None:
    """One writer per run folder: a live one is named, exit 2 (a killed one holds nothing)."""
    try:
        folder.lock()
    except RunLocked as err:
        raise InputError(str(folder.path), str(err)) from None


def _leftovers(folder: RunFolder) -> frozenset[str]:
    """The file names that do not make ``folder`` taken: granwork's own, if they are all it holds
    and there is no checkpoint (a start killed before its first one)."""
    p = folder.path
    if p.is_dir() and not folder.exists() and {q.name for q in p.iterdir()} <= _OWN_FILES:
        return _OWN_FILES
    return frozenset()


def _fresh_folder(path: Path) -> RunFolder:
    """The folder for a new run, locked: made, or empty, or holding only what a start killed
    before its first checkpoint left (removed). Refused (exit 2), a folder is left as it was."""
    folder = RunFolder(path)
    try:
        if path.is_dir():  # locked before anything is written into it
            try:
                _lock(folder)
            except OSError:
                pass  # not writable: writable_problem says why
        problem = folder.writable_problem(ignore=_leftovers(folder))
        if problem:
            raise InputError("--out", f"{path}: {problem}")
        if not folder.locked:
            folder.path.mkdir(parents=True, exist_ok=True)
            try:
                _lock(folder)
            except OSError as err:
                raise InputError("--out", f"{path}: cannot be locked ({err.strerror})") from None
        if folder.exists():  # another start got its first checkpoint in before our lock
            raise InputError("--out", f"{path}: exists and is not empty (use --resume to continue a run, "
                             "or another --out)")
        for q in path.iterdir():  # a start killed before its first checkpoint: start again
            if q.name in _OWN_FILES and q.name != LOCK:
                q.unlink()
    except BaseException:
        folder.unlock()
        raise
    return folder


def _resume_experiment(args):
    """The experiment to continue and its folder, locked (a refusal leaves the folder as it was)."""
    folder = RunFolder(args.resume)
    if not folder.exists():
        raise InputError("--resume", f"{args.resume}: no {CHECKPOINT} here (not a granwork evolve run)")
    if args.experiment:
        raise InputError("--resume", "give either an experiment file or --resume RUN, not both")
    _lock(folder)
    try:
        return _resume_checked(args, folder), folder
    except BaseException:
        folder.unlock()
        raise


def _resume_checked(args, folder: RunFolder):
    try:  # checkpoint and journal whole and in agreement, checked before anything is touched
        st = folder.check_resumable()
    except ResumeError as err:
        raise InputError("--resume", str(err)) from None
    problem = probe_write(folder.path, folder.on_event)
    if problem:
        raise InputError("--resume", problem)
    for i, p in enumerate(st["population"]):
        try:
            material_from_dict(p["material"], f"population[{i}].material.")
        except InputError as err:
            raise InputError("--resume", f"{folder.checkpoint_path}: {err}") from None
    fixed = [n for n in _given(args) if n not in _RESUMABLE]
    if args.out is not None:
        fixed.insert(0, "out")
    if fixed:
        raise InputError(f"--{fixed[0].replace('_', '-')}", "cannot change when resuming (only --generations "
                         "and --workers can; the rest comes from the checkpoint)")
    d = dict(st["experiment"])
    if args.generations is not None:
        if args.generations < st["generation"]:
            raise InputError("--generations", f"the run already has {st['generation']} generations")
        d["generations"] = args.generations
    if args.workers is not None:
        d["workers"] = args.workers
    try:
        return experiment_from_dict(d)
    except InputError as err:
        if err.field in ("generations", "workers"):
            raise InputError(f"--{err.field}", str(err).split(": ", 1)[1]) from None
        raise InputError("--resume", f"{folder.checkpoint_path}: experiment.{err}") from None


def _check_engine(engine: str) -> None:
    if engine in ("lammps", "auto") and importlib.util.find_spec("lammps") is None:
        raise InputError("--engine", f"{engine} needs the lammps Python package (pip install lammps mpich), "
                         "or use --engine linear")


def _master(args, mpi_runner=None) -> int:
    """The master process (MPI rank 0 under mpiexec): it alone holds the run folder's lock, from
    before the folder is first written to the end."""
    if args.resume:
        exp, folder = _resume_experiment(args)
    else:
        exp = _experiment(args)
        _check_engine(exp.engine)
        folder = _fresh_folder(Path(args.out) if args.out else Path("runs") / exp.run_name())
    try:
        if args.resume:
            _check_engine(exp.engine)
        return _evolve(args, exp, folder, mpi_runner)
    finally:
        folder.unlock()


def _evolve(args, exp, folder: RunFolder, mpi_runner=None) -> int:
    from granwork.evolution.loop import Evolution, Interrupts
    from granwork.evolution.parallel import PoolRunner, SerialRunner, WorkerLost
    out = None if args.quiet else sys.stderr
    notes = []
    if mpi_runner is not None:
        runner = mpi_runner
        if exp.workers > 1:
            notes.append(f"workers = {exp.workers} ignored: the {runner.workers} MPI worker ranks evaluate")
    elif exp.workers > 1:
        runner = PoolRunner(exp.workers)
    else:
        runner = SerialRunner()
    execution = {"runner": runner.kind, "workers": runner.workers, "folder": str(folder.path),
                 "host": socket.gethostname()}
    if hasattr(runner, "ranks_per_evaluation"):
        execution["ranks_per_evaluation"] = runner.ranks_per_evaluation
    interrupts = Interrupts().install()
    started = folder.exists()
    evo = Evolution(exp, folder, runner, stream=out, interrupts=interrupts, execution=execution)
    try:
        if args.resume:
            evo.resume()
            if evo.generation >= exp.generations:
                print(f"{folder.path}: already complete ({evo.generation} generations)", file=sys.stderr)
                return 0
        else:
            folder.create()
            for note in notes:
                folder.log(note)
            evo.start()
        for note in notes:
            print(f"granwork: {note}", file=sys.stderr)
        evo.run()
    except (WorkerLost, OSError) as err:  # a dead worker, a full or vanished disk: the checkpoint stands
        evo.end_line()
        runner.close(cancel=True) if isinstance(err, OSError) else None
        what = str(err) if isinstance(err, WorkerLost) else f"cannot write the run ({err.strerror or err})"
        try:
            done = folder.read_checkpoint()["generation"]
        except (OSError, ValueError, KeyError, TypeError):
            done = None
        if done is not None:
            folder_note = f"generation {done} is checkpointed: continue with granwork evolve --resume {folder.path}"
        else:
            folder_note = "nothing was checkpointed"
        try:
            folder.log(f"stopped: {what}")
        except OSError:
            pass
        print(f"granwork: error: {what}; {folder_note}", file=sys.stderr)
        if mpi_runner is not None:
            from mpi4py import MPI
            MPI.COMM_WORLD.Abort(1)  # the worker ranks may be gone: do not wait for them
        return 1
    except KeyboardInterrupt:
        evo.end_line()
        runner.close(cancel=True)
        code = 143 if interrupts.signum == signal.SIGTERM else 130
        if folder.exists():
            # the checkpoint says: the generation being evaluated when the signal came is not in it
            try:
                done = folder.read_checkpoint()["generation"]
            except (OSError, ValueError, KeyError, TypeError):
                done = max(evo.generation - 1, 0)
            folder.log(f"interrupted; checkpoint at generation {done}")
            print(f"granwork: interrupted; generation {done} is checkpointed: continue with "
                  f"granwork evolve --resume {folder.path}", file=sys.stderr)
        else:
            if not started and folder.path.exists():
                shutil.rmtree(folder.path, ignore_errors=True)  # nothing resumable was made
            print("granwork: interrupted before the first generation was complete", file=sys.stderr)
        return code
    finally:
        interrupts.restore()
    runner.close()
    folder.log(f"done: {evo.generation} generations, {evo.counters['evaluations']} evaluations, "
               f"{evo.counters['failures']} failed, {evo.counters['cache_hits']} cache hits")
    print(f"{folder.path}: {evo.generation} generations done ({folder.results_path})", file=sys.stderr)
    return 0


def run(args) -> int:
    from granwork.evolution.parallel import ExecutorRunner, mpi_world_size
    size = mpi_world_size()
    if args.ranks_per_evaluation > 1:
        return _run_groups(args, size)
    if size == 1:
        return _master(args)
    from mpi4py import MPI
    from mpi4py.futures import MPICommExecutor
    with MPICommExecutor(MPI.COMM_WORLD, root=0) as executor:
        if executor is None:  # a worker rank: served evaluations until the master finished
            return 0
        return _master(args, ExecutorRunner(executor, size - 1))


def _run_groups(args, size: int) -> int:
    """``--ranks-per-evaluation K``: every rank in a group of K; rank 0 is the master."""
    from granwork.evolution.parallel import GroupRunner, serve, split_world
    k = args.ranks_per_evaluation
    if size % k:
        raise InputError("--ranks-per-evaluation", f"must divide the number of MPI ranks ({size}; run under "
                         f"mpiexec -n <a multiple of {k}>), got {k}")
    groups = split_world(k)
    if groups.world.Get_rank() != 0:
        serve(groups)
        return 0
    runner = GroupRunner(groups)
    try:
        return _master(args, runner)
    finally:
        runner.close()  # releases the serving ranks, also after an error on the master
