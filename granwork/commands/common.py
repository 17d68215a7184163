"""Options shared by the commands that simulate: model settings, fidelity and engine."""
from __future__ import annotations

import argparse
import math

from granwork.errors import InputError
from granwork.system.model import CONTACTS, DAMPING_SCHEMES, DEFAULT_FIDELITY, FIDELITIES, MIXINGS, SPECTRAL, model_for

ENGINES = ("lammps", "linear")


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


def positive_int(name: str, minimum: int = 1):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= {minimum}, got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= {minimum}, got {text!r}")
        return v
    return parse


def add_model_options(p: argparse.ArgumentParser, omega: bool = True) -> None:
    g = p.add_argument_group("model")
    g.add_argument("--fidelity", default=DEFAULT_FIDELITY, choices=list(FIDELITIES),
                   help=f"preset of numerical settings (default: {DEFAULT_FIDELITY}; published: exactly the "
                        "published simulator's; converged: the accuracy study's truth)")
    g.add_argument("--engine", default="lammps", choices=list(ENGINES),
                   help="lammps: molecular dynamics (default); linear: frequency-domain steady state")
    if omega:
        g.add_argument("--omega", type=positive_float("--omega"), help="angular drive frequency (default 10)")
    g.add_argument("--amplitude", type=positive_float("--amplitude"), help="drive amplitude (default 1e-3)")
    g.add_argument("--phase", type=finite_float("--phase"), help="phase of input 2 against input 1, radians (default 0)")
    g.add_argument("--contact", choices=CONTACTS, help="contact law (default harmonic, as published)")
    g.add_argument("--mixing", choices=MIXINGS, help="stiffness of a contact (default published)")
    g.add_argument("--damping-scheme", choices=DAMPING_SCHEMES, help="where -B v enters the integrator")
    g.add_argument("--spectral", choices=SPECTRAL, help="amplitude estimator (fft: published)")
    g.add_argument("--dt", type=positive_float("--dt"), help="time step (default D/40)")
    g.add_argument("--steps", type=positive_int("--steps", 100), help="samples per run (default 10000)")
    g.add_argument("--damping", type=positive_float("--damping"), help="viscous coefficient B (default 1)")


def model_from_args(args: argparse.Namespace):
    return model_for(args.fidelity, omega=getattr(args, "omega", None), amplitude=args.amplitude,
                     phase=args.phase, contact=args.contact, mixing=args.mixing,
                     damping_scheme=args.damping_scheme, spectral=args.spectral, dt=args.dt,
                     steps=args.steps, damping=args.damping)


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
