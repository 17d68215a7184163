"""Options shared by the commands that simulate: model settings, fidelity and engine."""
from __future__ import annotations

import argparse
import math

from granwork.errors import InputError
from granwork.system.model import DEFAULT_FIDELITY, FIDELITIES, SPECS, Model, apply, option, preset

ENGINES = ("lammps", "linear", "harmonic")


def positive_float(name: str):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number > 0, got {text!r}") from None
        if not math.isfinite(v) or v <= 0:
            raise argparse.ArgumentTypeError(f"{name} must be a finite number > 0, got {text!r}")
        return v
    return parse


def finite_float(name: str):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name} must be a finite number, got {text!r}")
        return v
    return parse


def positive_int(name: str, minimum: int = 1, maximum: int | None = None):
    allowed = f"an integer >= {minimum}" if maximum is None else f"an integer in [{minimum}, {maximum}]"

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be {allowed}, got {text!r}") from None
        if v < minimum or (maximum is not None and v > maximum):
            raise argparse.ArgumentTypeError(f"{name} must be {allowed}, got {text!r}")
        return v
    return parse


class _Explicit(argparse.Action):
    """Stores the value and notes that the option was given: a default of --fidelity or --engine
    must not outrank a material file's own model (flag > material's model > default)."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        given = set(getattr(namespace, "_explicit", set()))
        setattr(namespace, "_explicit", given | {self.dest})


def given(args: argparse.Namespace, dest: str) -> bool:
    return dest in getattr(args, "_explicit", set())


def _field_type(key: str):
    spec = SPECS[key]

    def parse(text: str):
        try:
            return spec.parse(text, option(key))
        except InputError as err:
            raise argparse.ArgumentTypeError(str(err)) from None
    parse.__name__ = spec.kind.__name__  # argparse names the type in its messages
    return parse


def _field_help(key: str) -> str:
    spec, published = SPECS[key], getattr(Model(), key)
    shown = "none" if published is None else str(published).lower() if spec.kind is bool else f"{published:g}" \
        if isinstance(published, float) else str(published)
    return f"{spec.help}: {spec.allowed()}; the published model's: {shown}"


def add_model_fields(g, omega: bool = True) -> None:
    """One option per granwork.model.Model field, derived from its Spec; not given: None."""
    for key, spec in SPECS.items():
        if key == "omega" and not omega:
            continue
        flag = option(key)
        if spec.kind is bool:
            g.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=_field_help(key))
        elif spec.kind is str:
            g.add_argument(flag, choices=spec.choices, default=None, help=_field_help(key))
        else:
            g.add_argument(flag, type=_field_type(key), default=None, metavar=spec.kind.__name__.upper(),
                           help=_field_help(key))


def add_model_options(p: argparse.ArgumentParser, omega: bool = True) -> None:
    g = p.add_argument_group("model")
    g.add_argument("--fidelity", default=DEFAULT_FIDELITY, choices=list(FIDELITIES), action=_Explicit,
                   help=f"preset of numerical settings (default: the material file's model, else {DEFAULT_FIDELITY}; "
                        "published: exactly the published simulator's; converged: the accuracy study's truth)")
    g.add_argument("--engine", default="lammps", choices=list(ENGINES), action=_Explicit,
                   help="lammps: molecular dynamics; linear: frequency-domain steady state; harmonic: the "
                        "nonlinear periodic steady state by harmonic balance (default: the material file's "
                        "engine, else lammps)")
    add_model_fields(g, omega)


def field_overrides(args: argparse.Namespace) -> dict:
    """The Model fields given on the command line."""
    return {k: getattr(args, k) for k in SPECS if getattr(args, k, None) is not None}


def model_from_args(args: argparse.Namespace, material=None):
    """The model of a command: ``--fidelity`` if given, else the material file's model, else the
    default preset; then every field option given on top (flag > material's model > default)."""
    scoring = getattr(material, "scoring", None)
    if given(args, "fidelity") or scoring is None or scoring.model is None:
        base = preset(args.fidelity)
    else:
        base = scoring.model
    return apply(base, field_overrides(args), option)


def engine_from_args(args: argparse.Namespace, material=None) -> str:
    """``--engine`` if given, else the engine the material file says scored it, else lammps."""
    scoring = getattr(material, "scoring", None)
    if given(args, "engine") or scoring is None or scoring.engine is None:
        return args.engine
    return scoring.engine


def require(cond: bool, field: str, message: str) -> None:
    if not cond:
        raise InputError(field, message)


def open_run(text: str):
    """The evolution run at ``text`` (a run folder or its run.h5), refused in one line if absent,
    unreadable or empty."""
    from pathlib import Path
    from granwork.evolution.runstore import RESULTS, Run
    path = Path(text)
    results = path / RESULTS if path.is_dir() else path
    if not results.exists():
        raise InputError("RUN", f"{text}: no {RESULTS} (not a granwork evolve run folder)")
    try:
        run = Run(path)
    except (OSError, KeyError) as err:
        raise InputError("RUN", f"{results}: cannot be read as a granwork run ({err})") from None
    if len(run.steps) == 0:
        raise InputError("RUN", f"{results}: no generation recorded yet")
    return run
