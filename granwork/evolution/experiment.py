"""An evolution experiment as a TOML file, strictly checked, with command-line overrides.

::

    name = "single_nand"          # names the run folder runs/<name>-seed<seed>
    seed = 1
    population = 50
    generations = 500             # AFPO steps after the random initial population (generation 0)
    objectives = ["nand@10"]      # GATE@OMEGA, gates: nand and or nor xor xnor
    engine = "lammps"             # lammps | linear | auto (linear screens, MD confirms)
    fidelity = "published"        # accurate (the default), published or converged (granwork.model)
    workers = 1                   # local processes (under mpiexec the MPI ranks are the workers)

    [lattice]                     # optional
    rows = 5
    cols = 6
    # source = 3, output = 27     # default: the lattice's

    [evolve]                      # optional evolvable extras (the paper's Fig. 3)
    omega = false                 # the drive frequency, 0.1 grid in omega_range
    omega_range = [1.0, 54.0]
    omega_sigma = 1.0
    phase = false                 # phase of input 2 against input 1, 0.01 rad grid in [0, 2 pi)
    phase_sigma = 0.3927
    output = false                # the output particle

    [model]                       # optional overrides of the model: any granwork.system.model.Model field,
    # amplitude = 1e-3, steps = 10000, damping = 1.0, ...   checked by its Spec ("none" for a null)

    [selection]                   # optional: what AFPO's selection compares (reported F unchanged)
    fitness = "rounded"           # rounded (default: the published F, gains rounded to 2 decimals,
                                  #   equal (age, F) decided by the lower id) | tiebreak (the same,
                                  #   equal (age, F) decided by the unrounded F first) | unrounded
                                  #   (dominance on the unrounded F = max |t - G| of the raw gains)
    fill = "fronts"               # fronts (default: whole (age, objectives) fronts in turn) |
                                  #   objectives (the (age, objectives) front, then the fittest)
    max_error_estimate = 0.02     # optional: a candidate scored by the linear engine whose
                                  #   error_estimate (the predicted contact opening,
                                  #   granwork.measure.errors) is above this is refused: worst
                                  #   objectives, so selection drops it; MD results are never
                                  #   refused (default: none)

    [polish]                      # optional: memetic AFPO, members polished with the linear
    every = 10                    #   gradient (keys and meaning: granwork.evolution.memetic)

Unknown keys, wrong types and out-of-range values are ``InputError``s naming the key.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from granwork import resources
from granwork.evolution.afpo import GenomeSpace
from granwork.errors import InputError
from granwork.system.geometry import MIN_COLS, Lattice
from granwork.system.material import MAX_SIDE
from granwork.system.model import DEFAULT_FIDELITY, FIDELITIES, SPECS, Model, apply, preset, validate
from granwork.measure.objectives import DEFAULT_OBJECTIVES, Objective, parse_objectives, resolve

ENGINES = ("lammps", "linear", "auto")
SELECTION_FITNESS = ("rounded", "tiebreak", "unrounded")
SELECTION_FILLS = ("fronts", "objectives")
DEFAULT_SELECTION = {"fitness": "rounded", "fill": "fronts"}
# `granwork evolve` with no experiment: the best configuration measured (memetic AFPO, mean best
# MD F 0.020 over seeds 1-5 against 0.188 for plain AFPO of the same length, README "Gradient
# design"); the paper's exact setups stay as single_nand.toml and polycomputation.toml
DEFAULT_EXPERIMENT = "single_nand_gradient"


@dataclass(frozen=True)
class Experiment:
    name: str = "single_nand"
    description: str = ""
    seed: int = 1
    population: int = 50
    generations: int = 500
    objectives: tuple[str, ...] = DEFAULT_OBJECTIVES
    engine: str = "lammps"
    fidelity: str = DEFAULT_FIDELITY  # the paper's experiment files say "published"
    workers: int = 1
    out: str | None = None
    lattice: dict = field(default_factory=dict)
    evolve: dict = field(default_factory=dict)
    model: dict = field(default_factory=dict)
    selection: dict = field(default_factory=dict)
    polish: dict = field(default_factory=dict)  # memetic AFPO (granwork.evolution.memetic); {} = off

    # --- derived -----------------------------------------------------------------------------
    def model_settings(self) -> Model:
        """The preset ``fidelity`` with the ``[model]`` fields on top (a None there sets None)."""
        return apply(preset(self.fidelity, "fidelity"), self.model, lambda key: f"model.{key}")

    def genome_space(self) -> GenomeSpace:
        ev = self.evolve
        return GenomeSpace(rows=self.lattice.get("rows", 5), cols=self.lattice.get("cols", 6),
                           source=self.lattice.get("source"), output=self.lattice.get("output"),
                           evolve_output=ev.get("output", False), evolve_omega=ev.get("omega", False),
                           omega_range=tuple(ev.get("omega_range", (1.0, 54.0))),
                           omega_sigma=ev.get("omega_sigma", 1.0), evolve_phase=ev.get("phase", False),
                           phase_sigma=ev.get("phase_sigma", math.pi / 8))

    def objective_list(self) -> tuple[Objective, ...]:
        return resolve(parse_objectives(list(self.objectives)), self.evolve.get("omega", False),
                       self.model_settings().omega)

    def selection_fitness(self) -> str:
        """What selection compares: "rounded" (published), "tiebreak" or "unrounded"."""
        return self.selection.get("fitness", DEFAULT_SELECTION["fitness"])

    def selection_fill(self) -> str:
        """How the population is refilled after the age-fitness front: "fronts" or "objectives"."""
        return self.selection.get("fill", DEFAULT_SELECTION["fill"])

    def max_error_estimate(self) -> float | None:
        """Linear-engine candidates whose error estimate is above this are refused (None: none are)."""
        return self.selection.get("max_error_estimate")

    def run_name(self) -> str:
        return f"{self.name}-seed{self.seed}"

    def science(self) -> dict:
        """The settings that determine the run's results (not where or how widely it runs)."""
        d = self.to_dict()
        del d["workers"], d["out"]
        return d

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["objectives"] = list(self.objectives)
        if "omega_range" in d["evolve"]:
            d["evolve"]["omega_range"] = list(d["evolve"]["omega_range"])
        return d


# --- checking --------------------------------------------------------------------------------

def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _int(key: str, v, lo: int, hi: int | None = None) -> int:
    if not _is_int(v) or v < lo or (hi is not None and v > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise InputError(key, f"must be an integer {rng}, got {v!r}")
    return v


def _real(key: str, v, positive: bool = False) -> float:
    if not _is_real(v) or (positive and v <= 0):
        raise InputError(key, f"must be a finite number{' > 0' if positive else ''}, got {v!r}")
    return float(v)


def _bool(key: str, v) -> bool:
    if not isinstance(v, bool):
        raise InputError(key, f"must be true or false, got {v!r}")
    return v


def _str(key: str, v, choices=None) -> str:
    if not isinstance(v, str):
        raise InputError(key, f"must be a string, got {v!r}")
    if choices is not None and v not in choices:
        raise InputError(key, f"must be one of {', '.join(choices)}, got {v!r}")
    return v


def _table(key: str, v) -> dict:
    if not isinstance(v, dict):
        raise InputError(key, "must be a table")
    return v


def _unknown(prefix: str, given: dict, allowed) -> None:
    extra = sorted(set(given) - set(allowed))
    if extra:
        raise InputError(f"{prefix}{extra[0]}", f"unknown key (allowed: {', '.join(sorted(allowed))})")


_LATTICE_KEYS = ("rows", "cols", "source", "output")
_EVOLVE_KEYS = ("omega", "omega_range", "omega_sigma", "phase", "phase_sigma", "output")
_SELECTION_KEYS = ("fitness", "fill", "max_error_estimate")
_TOP_KEYS = ("name", "description", "seed", "population", "generations", "objectives", "engine",
             "fidelity", "workers", "out", "lattice", "evolve", "model", "selection", "polish")


def from_dict(d: dict, where: str = "") -> Experiment:
    """Check every key and value; returns the experiment with defaults filled in."""
    _unknown(where, d, _TOP_KEYS)
    kw: dict[str, Any] = {}
    if "name" in d:
        name = _str(f"{where}name", d["name"])
        if not name or any(c in name for c in "/\\\0") or name.startswith("."):
            raise InputError(f"{where}name", f"must be a non-empty file-name-safe string, got {name!r}")
        kw["name"] = name
    if "description" in d:
        kw["description"] = _str(f"{where}description", d["description"])
    if "seed" in d:
        kw["seed"] = _int(f"{where}seed", d["seed"], 0)
    if "population" in d:
        kw["population"] = _int(f"{where}population", d["population"], 2)
    if "generations" in d:
        kw["generations"] = _int(f"{where}generations", d["generations"], 1)
    if "workers" in d:
        kw["workers"] = _int(f"{where}workers", d["workers"], 1)
    if "engine" in d:
        kw["engine"] = _str(f"{where}engine", d["engine"], ENGINES)
    if "fidelity" in d:
        kw["fidelity"] = _str(f"{where}fidelity", d["fidelity"], tuple(FIDELITIES))
    if "out" in d and d["out"] is not None:
        kw["out"] = _str(f"{where}out", d["out"])
    if "objectives" in d:
        kw["objectives"] = tuple(o.label for o in parse_objectives(d["objectives"], f"{where}objectives"))
    lat = _table(f"{where}lattice", d.get("lattice", {}))
    _unknown(f"{where}lattice.", lat, _LATTICE_KEYS)
    lattice = {}
    for key in ("rows", "cols"):
        if key in lat:
            lattice[key] = _int(f"{where}lattice.{key}", lat[key], MIN_COLS if key == "cols" else 2, MAX_SIDE)
    n = lattice.get("rows", 5) * lattice.get("cols", 6)
    for key in ("source", "output"):
        if key in lat:
            lattice[key] = _int(f"{where}lattice.{key}", lat[key], 0, n - 1)
    evo = _table(f"{where}evolve", d.get("evolve", {}))
    _unknown(f"{where}evolve.", evo, _EVOLVE_KEYS)
    evolve: dict[str, Any] = {}
    for key in ("omega", "phase", "output"):
        if key in evo:
            evolve[key] = _bool(f"{where}evolve.{key}", evo[key])
    for key in ("omega_sigma", "phase_sigma"):
        if key in evo:
            evolve[key] = _real(f"{where}evolve.{key}", evo[key], True)
    if "omega_range" in evo:
        r = evo["omega_range"]
        if (not isinstance(r, (list, tuple)) or len(r) != 2 or not all(_is_real(v) for v in r)
                or not 0 < r[0] < r[1]):
            raise InputError(f"{where}evolve.omega_range", f"must be [lo, hi] with 0 < lo < hi, got {r!r}")
        evolve["omega_range"] = (float(r[0]), float(r[1]))
    mod = _table(f"{where}model", d.get("model", {}))
    _unknown(f"{where}model.", mod, SPECS)
    model = {k: SPECS[k].check(v, f"{where}model.{k}") for k, v in mod.items()}
    sel = _table(f"{where}selection", d.get("selection", {}))
    _unknown(f"{where}selection.", sel, _SELECTION_KEYS)
    selection = {}
    if "fitness" in sel:
        selection["fitness"] = _str(f"{where}selection.fitness", sel["fitness"], SELECTION_FITNESS)
    if "fill" in sel:
        selection["fill"] = _str(f"{where}selection.fill", sel["fill"], SELECTION_FILLS)
    if "max_error_estimate" in sel:
        v = sel["max_error_estimate"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v <= 10:
            raise InputError(f"{where}selection.max_error_estimate", f"must be a number in (0, 10], got {v!r}")
        selection["max_error_estimate"] = float(v)
    from granwork.evolution.memetic import check_table
    polish = check_table(d.get("polish", {}), where)
    exp = Experiment(**kw, lattice=lattice, evolve=evolve, model=model, selection=selection, polish=polish)
    check(exp, where)
    return exp


def check(exp: Experiment, where: str = "") -> None:
    """Cross-field checks: ports on the lattice, frequencies below Nyquist, objectives usable."""
    space = exp.genome_space()
    lat = Lattice(space.rows, space.cols)
    src, out = space.source_index, space.fixed_output
    if src == out and not space.evolve_output:
        raise InputError(f"{where}lattice.output", f"must differ from the source ({src})")
    if lat.n < 4:
        raise InputError(f"{where}lattice.rows", "the lattice needs at least 4 particles")
    objectives = exp.objective_list()  # a GATE without @OMEGA: the evolved or the model's omega
    model = exp.model_settings()
    omegas = [o.omega for o in objectives if o.omega is not None]
    if space.evolve_omega:
        omegas += list(space.omega_range)
    validate(model, lat, omegas)


def load(path: str | Path) -> Experiment:
    from granwork.files import read_text
    text = read_text(path, "experiment TOML")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError(str(path), f"is not valid TOML ({err})") from None
    return from_dict(data)


def builtin(name: str):
    """The experiment file shipped with the package under ``name`` (``single_nand``, ...)."""
    return resources.experiments().joinpath(f"{name}.toml")


def locate(arg: str):
    """An experiment argument as a file: an existing path, else a shipped experiment named by it
    (``single_nand``, ``single_nand.toml`` or ``experiments/single_nand.toml``), so the README's
    commands work from any folder once the package is installed."""
    if Path(arg).exists():
        return Path(arg)
    stem = Path(arg).name[:-5] if arg.endswith(".toml") else Path(arg).name
    if stem in resources.experiment_names() and Path(arg).parent.name in ("", "experiments"):
        return builtin(stem)
    return Path(arg)  # read_text reports it missing


def with_overrides(exp: Experiment, top: dict | None = None, lattice: dict | None = None,
                   evolve: dict | None = None, model: dict | None = None,
                   selection: dict | None = None, polish: dict | None = None) -> Experiment:
    """The experiment with command-line values (None: not given) applied, checked again."""
    d = exp.to_dict()
    for k, v in (top or {}).items():
        if v is not None:
            d[k] = v
    for table, values in (("lattice", lattice), ("evolve", evolve), ("model", model), ("selection", selection),
                          ("polish", polish)):
        for k, v in (values or {}).items():
            if v is not None:
                d[table][k] = v
    return from_dict(d)
