"""The simulated model and its numerical settings, with named fidelity presets.

``Model`` holds everything that is not the material: contact law, stiffness mixing, drive,
damping, integrator settings and the spectral estimator. ``FIDELITIES`` maps a preset name to
settings; ``published`` reproduces the published simulator (REFERENCE.md) exactly.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from functools import lru_cache

from granwork.errors import InputError
from granwork.system.geometry import Lattice

CONTACTS = ("harmonic", "lj")
MIXINGS = ("published", "series")
# How the viscous force -B v enters velocity Verlet:
#   published   : v of the previous full step (the published code; first order in dt)
#   half-step   : v at the half step, LAMMPS's own fix viscous (first order)
#   second-order: fix viscous with the mass raised by B dt/2, which cancels the first-order
#                 term exactly (effective_mass below); O(dt^2) at no extra cost
DAMPING_SCHEMES = ("published", "half-step", "second-order")
SPECTRAL = ("fft", "projection")
ORBIT_STARTS = ("off", "opening", "always")


class Spec:
    """What one ``Model`` field admits: the single definition behind its command-line option
    (``commands.common.add_model_options``), its ``[model]`` key in an experiment TOML and its key
    in a material file's ``"model"`` object.

    ``kind`` is str (one of ``choices``), float, int or bool; numbers may be bounded below and
    above (``*_open``: the bound itself excluded). A ``nullable`` field also takes None: JSON
    ``null``, or ``"none"`` on the command line and in TOML (which has no null)."""

    def __init__(self, kind: type, help: str, choices: tuple = (), low: float | None = None,
                 low_open: bool = False, high: float | None = None, high_open: bool = False,
                 nullable: bool = False):
        self.kind, self.help, self.choices = kind, help, tuple(choices)
        self.low, self.low_open, self.high, self.high_open = low, low_open, high, high_open
        self.nullable = nullable

    def allowed(self) -> str:
        if self.kind is str:
            text = f"one of {', '.join(self.choices)}"
        elif self.kind is bool:
            text = "true or false"
        else:
            what = "an integer" if self.kind is int else "a finite number"
            lo = None if self.low is None else f"{'>' if self.low_open else '>='} {self.low:g}"
            hi = None if self.high is None else f"{'<' if self.high_open else '<='} {self.high:g}"
            if lo and hi:
                text = f"{what} in {'(' if self.low_open else '['}{self.low:g}, {self.high:g}{')' if self.high_open else ']'}"
            else:
                text = " ".join(x for x in (what, lo or hi) if x)
        return text + (" or none" if self.nullable else "")

    def check(self, value, label: str):
        """``value`` (from JSON, TOML or ``parse``) as the field's Python value, or InputError(label)."""
        if self.nullable and (value is None or value == "none"):
            return None
        bad = InputError(label, f"must be {self.allowed()}, got {value!r}")
        if self.kind is str:
            if not isinstance(value, str) or value not in self.choices:
                raise bad
            return value
        if self.kind is bool:
            if not isinstance(value, bool):
                raise bad
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        if self.kind is int and not isinstance(value, int):
            raise bad
        try:
            v = float(value)
        except OverflowError:
            raise bad from None
        if not math.isfinite(v):
            raise bad
        if self.low is not None and (v <= self.low if self.low_open else v < self.low):
            raise bad
        if self.high is not None and (v >= self.high if self.high_open else v > self.high):
            raise bad
        return int(value) if self.kind is int else v

    def parse(self, text: str, label: str):
        """Command-line text -> the field's value, or InputError(label). A null stays the text
        "none" (None means "not given" on a command line); ``check`` makes it None."""
        if self.nullable and text.strip().lower() == "none":
            return "none"
        if self.kind in (int, float):
            try:
                value = int(text) if self.kind is int else float(text)
            except ValueError:
                raise InputError(label, f"must be {self.allowed()}, got {text!r}") from None
            return self.check(value, label)
        return self.check(text, label)


def _f(default, kind: type, help: str, **spec):
    return field(default=default, metadata={"spec": Spec(kind, help, **spec)})


@dataclass(frozen=True)
class Model:
    """The model's fields. The defaults are the published simulator's (the ``published`` preset);
    the commands start from the preset ``DEFAULT_FIDELITY`` instead (``model_for``).

    The run's length is counted either in steps (``steps`` samples, the leading ``discard``
    fraction dropped: the published 10,000 and 0.5, the same on every lattice) or in time units
    (``settle`` dropped, then ``record`` kept, whatever dt the lattice gets): exactly one pair
    is set. ``resolve(lattice)`` turns durations into steps; the engines work with steps."""
    contact: str = _f("harmonic", str, "contact law", choices=CONTACTS)
    lj_match: str = _f("touching", str, "separation where the lj epsilon matches the harmonic stiffness k_ij/D^2 "
                       "(touching: eps = k_ij/72; relaxed: at the lattice spacing, about 0.36 of that)",
                       choices=("touching", "relaxed"))
    mixing: str = _f("published", str, "stiffness of a contact from its two disks'", choices=MIXINGS)
    damping_scheme: str = _f("published", str, "which velocity the viscous force -B v uses in velocity Verlet",
                             choices=DAMPING_SCHEMES)
    spectral: str = _f("fft", str, "amplitude estimator (fft: the published interpolated FFT)", choices=SPECTRAL)
    omega: float = _f(10.0, float, "angular drive frequency, rad per time unit", low=0, low_open=True)
    amplitude: float = _f(1e-3, float, "drive amplitude", low=0, low_open=True)
    phase: float = _f(0.0, float, "phase of input 2 against input 1 and the source, radians")
    damping: float = _f(1.0, float, "viscous coefficient B in -B v", low=0, low_open=True)
    mass: float = _f(1.0, float, "disk mass", low=0, low_open=True)
    dt_ratio: float = _f(40.0, float, "time step D / dt_ratio, unless dt is given", low=0, low_open=True)
    dt: float | None = _f(None, float, "time step (none: D / dt_ratio)", low=0, low_open=True, nullable=True)
    steps: int | None = _f(10_000, int, "samples of the run, step 0 included (none: from settle and record)",
                           low=100, nullable=True)
    discard: float | None = _f(0.5, float, "leading fraction of the samples dropped as transient",
                               low=0, high=1, high_open=True, nullable=True)
    settle: float | None = _f(None, float, "time units dropped as transient (with record: instead of steps)",
                              low=0, nullable=True)
    record: float | None = _f(None, float, "time units recorded after settle (with settle: instead of steps)",
                              low=0, low_open=True, nullable=True)
    rounding: int | None = _f(2, int, "decimals the gains are rounded to before scoring (none: unrounded)",
                              low=0, high=12, nullable=True)
    fire_ftol: float = _f(1e-11, float, "FIRE relaxation stops when sum |F components| < fire_ftol",
                          low=0, low_open=True)
    warm_start: bool = _f(False, bool, "start the driven run on the discrete linear steady state")
    orbit_start: str = _f("off", str, "with warm_start, start on the nonlinear periodic orbit of the discrete "
                          "recurrence (harmonic balance, granwork.linear.orbit) instead: off, where the linear "
                          "model predicts a contact opening, or always", choices=ORBIT_STARTS)
    relax_newton: bool = _f(False, bool, "after FIRE, Newton steps to the exact energy minimum (the packing "
                                         "the same on any number of ranks)")
    linear_correction: bool = _f(False, bool, "add G_linear - G_linear,discrete to MD gains")
    min_periods: float = _f(0.0, float, "lengthen the recorded window to this many periods of the lowest omega",
                            low=0)
    adaptive: bool = _f(False, bool, "run a frequency again, longer settle and finer step, where its error "
                                     "estimate exceeds tolerance (granwork.adaptive)")
    tolerance: float = _f(1e-3, float, "the worst gain error an adaptive run aims at, |G - G_conv|/max(G_conv, 0.1)",
                          low=0, low_open=True)
    rerun_above: float | None = _f(None, float, "without adaptive: a frequency whose error estimate exceeds this "
                                   "is run again as adaptive runs it, to tolerance (none: never)",
                                   low=0, low_open=True, nullable=True)

    def timestep(self, lattice: Lattice) -> float:
        return self.dt if self.dt is not None else lattice.diameter / self.dt_ratio

    def in_time_units(self) -> bool:
        return self.settle is not None

    @property
    def orbit_warm_start(self) -> bool:
        """The MD start may be a copy's nonlinear periodic orbit (granwork.linear.orbit), so its gains
        get that orbit's own time-step correction: the warm start with ``orbit_start`` on."""
        return self.warm_start and self.orbit_start != "off"

    def resolve(self, lattice: Lattice) -> "Model":
        """This model counted in steps on ``lattice``: ``settle`` + ``record`` time units become
        ``round((settle + record) / dt) + 1`` samples with the first ``round(settle / dt)``
        discarded (the accuracy study's convention); a model in steps is returned as it is."""
        if self.settle is None:
            return self
        dt = self.timestep(lattice)
        start = int(round(self.settle / dt))
        steps = int(round((self.settle + self.record) / dt)) + 1
        return replace(self, steps=steps, discard=start / steps, settle=None, record=None)

    def record_start(self) -> int:
        if self.steps is None:
            raise ValueError("a model in time units has no step count: resolve(lattice) it first")
        return int(round(self.steps * self.discard))

    def for_omegas(self, lattice: Lattice, omegas) -> "Model":
        """This model on ``lattice`` (``resolve``), the run lengthened, if needed, so that the
        recorded window holds ``min_periods`` periods of the lowest of ``omegas`` (the settle
        time stays)."""
        model = self.resolve(lattice)
        if not model.min_periods or not omegas:
            return model
        dt = model.timestep(lattice)
        start = model.record_start()
        need = math.ceil(model.min_periods * 2 * math.pi / (min(omegas) * dt))
        if model.steps - start >= need:
            return model
        steps = start + need
        return replace(model, steps=steps, discard=start / steps)

    def to_dict(self) -> dict:
        return asdict(self)


SPECS: dict[str, Spec] = {f.name: f.metadata["spec"] for f in fields(Model)}


def option(key: str) -> str:
    """The command-line option of a Model field: dt_ratio -> --dt-ratio."""
    return "--" + key.replace("_", "-")
_STEP_KEYS, _TIME_KEYS = ("steps", "discard"), ("settle", "record")


def apply(base: Model, overrides: dict, label=lambda key: key) -> Model:
    """``base`` with ``overrides`` (field -> value, None included: it sets None), each checked
    against its ``Spec``; InputError names ``label(field)``.

    Counting in steps and in time units exclude each other: steps or discard given switch a
    model in time units to steps (discard, if not given, keeps its settle : record split);
    settle or record given switch a model in steps to time units (then both are needed)."""
    unknown = sorted(set(overrides) - set(SPECS))
    if unknown:
        raise InputError(label(unknown[0]), f"unknown model field (allowed: {', '.join(SPECS)})")
    o = {k: SPECS[k].check(v, label(k)) for k, v in overrides.items()}
    steps_given = [k for k in _STEP_KEYS if o.get(k) is not None]
    time_given = [k for k in _TIME_KEYS if o.get(k) is not None]
    if steps_given and time_given:
        raise InputError(label(time_given[0]), f"counts the run in time units; {label(steps_given[0])} counts "
                                               "it in steps: give one or the other")
    if steps_given and base.in_time_units():
        o.setdefault("settle", None)
        o.setdefault("record", None)
        if o.get("steps") is None:
            raise InputError(label("discard"), f"the model counts time units ({label('settle')}, "
                                               f"{label('record')}): give {label('steps')} too")
        o.setdefault("discard", base.settle / (base.settle + base.record))
    if time_given and not base.in_time_units():
        o.setdefault("steps", None)
        o.setdefault("discard", None)
        for k in _TIME_KEYS:
            if o.get(k) is None:
                raise InputError(label(k), f"the model counts steps: give both {label('settle')} and "
                                           f"{label('record')} to count time units")
    model = replace(base, **o)
    check_length(model, label)
    return model


def check_length(model: Model, label=lambda key: key) -> None:
    """Exactly one way of counting the run: (steps, discard) or (settle, record)."""
    by_steps = [model.steps is not None, model.discard is not None]
    by_time = [model.settle is not None, model.record is not None]
    if any(by_steps) and any(by_time):
        k = _TIME_KEYS[by_time.index(True)]
        raise InputError(label(k), f"must be none when {label('steps')} and {label('discard')} count the run")
    if not all(by_steps) and not all(by_time):
        missing = ([k for k, v in zip(_STEP_KEYS, by_steps) if not v] if any(by_steps) else
                   [k for k, v in zip(_TIME_KEYS, by_time) if not v] if any(by_time) else ["steps"])
        raise InputError(label(missing[0]), "is needed: the run is counted by steps and discard, or by "
                                            "settle and record (time units)")


FIDELITIES: dict[str, dict] = {
    # exactly the published simulator's settings (REFERENCE.md); reproduces its numbers to 1e-6:
    # dt = D/40, 10,000 samples from rest, the first half discarded, on every lattice
    "published": {},
    # chosen from `granwork bench accuracy` (the README's Accuracy table; its history:
    # docs/history/accuracy.md): worst gain error <= 8e-4 of the converged model over the
    # linear-regime materials at omega 10 and 20, at a quarter of the published steps.
    # Second-order damping at the published dt, a start on the discrete linear steady state, 4
    # time units settled, 2 fitted over whole periods, the linear part of the time-step error
    # removed. (On the 5 x 6 lattice: 2275 samples, the first 1516 discarded.)
    # Where the linear response comes within half the drive of opening a contact, the copy starts
    # on its nonlinear orbit instead, corrected by the orbit's own time-step error (orbit_start;
    # held-out worst 3.6e-2 -> 7.3e-4, docs/history/accuracy.md); elsewhere bit for bit as before.
    # A frequency whose own estimate says 1% or worse (ten tolerances: a copy driven past a fold
    # that no orbit start found, held2 #3 48% off before the pseudo-transient rescue found its
    # orbit; fold9012 #8, whose orbit past the fold is unstable) is run again as `adaptive` runs
    # it; no random population material came near (docs/history/accuracy.md), so their cost is
    # unchanged.
    "accurate": dict(damping_scheme="second-order", dt_ratio=40.0, warm_start=True, linear_correction=True,
                     steps=None, discard=None, settle=4.0, record=2.0, spectral="projection", min_periods=2.0,
                     orbit_start="opening", rerun_above=1e-2),
    # `accurate` where its own error estimate is within 1e-3, a second run (longer settle, finer
    # step, chosen from the estimate) where it is not: contacts that open (granwork.adaptive)
    "adaptive": dict(damping_scheme="second-order", dt_ratio=40.0, warm_start=True, linear_correction=True,
                     steps=None, discard=None, settle=4.0, record=2.0, spectral="projection", min_periods=2.0,
                     adaptive=True, orbit_start="opening"),
    # the definition of truth (granwork.accuracy.truth): second-order at D/640 from rest, 40 time
    # units with 28 settled
    "converged": dict(damping_scheme="second-order", dt_ratio=640.0, steps=None, discard=None, settle=28.0,
                      record=12.0, spectral="projection"),
}
# The preset every command starts from unless told otherwise (--fidelity, an experiment's
# `fidelity`, a material file's "model"); the paper's experiment files say "published".
DEFAULT_FIDELITY = "accurate"


def preset(fidelity: str = DEFAULT_FIDELITY, label: str = "--fidelity") -> Model:
    if fidelity not in FIDELITIES:
        raise InputError(label, f"must be one of {', '.join(FIDELITIES)}, got {fidelity!r}")
    return replace(Model(), **FIDELITIES[fidelity])


def model_for(fidelity: str = DEFAULT_FIDELITY, **overrides) -> Model:
    """The preset ``fidelity`` with explicit overrides (``None`` values are ignored: not given)."""
    return apply(preset(fidelity), {k: v for k, v in overrides.items() if v is not None})


@lru_cache(maxsize=64)
def top_frequency(lattice: Lattice, mixing: str, contact: str, mass: float) -> float:
    """omega_max of the all-10 material on ``lattice``: no material of the model has a stiffer
    contact (the ports held, as when driven)."""
    import numpy as np
    import scipy.sparse.linalg
    from granwork.linear import packing as linear
    pos = lattice.positions()
    k = np.full(lattice.n, 10.0)
    H = linear.hessian_sparse(pos, k, lattice.diameter, lattice.lx, lattice.ly, mixing, contact)
    if H.shape[0] <= 400:
        lam = float(np.linalg.eigvalsh(H.toarray())[-1])
    else:
        lam = float(scipy.sparse.linalg.eigsh(H, k=1, which="LA", return_eigenvectors=False, tol=1e-6)[0])
    return math.sqrt(lam / mass)


def lagged_damping_radius(dt: float, omegas, damping: float, mass: float):
    """Spectral radius ``[len(omegas)]`` of one step of velocity Verlet whose viscous force uses the
    previous step's velocity (the published scheme), for modes of angular frequency ``omegas``:
    x' = x + v dt + a dt^2/2, a' = (-m w^2 x' - B v)/m, v' = v + (a + a') dt/2 on (x, v, a)."""
    import numpy as np
    w2 = np.asarray(omegas, float) ** 2
    b = damping / mass
    A = np.zeros((len(w2), 3, 3))
    A[:, 0] = [1.0, dt, dt * dt / 2]
    A[:, 2, 0] = -w2
    A[:, 2, 1] = -w2 * dt - b
    A[:, 2, 2] = -w2 * dt * dt / 2
    A[:, 1] = np.array([0.0, 1.0, dt / 2]) + A[:, 2] * dt / 2
    return np.max(np.abs(np.linalg.eigvals(A)), axis=-1)


@lru_cache(maxsize=64)
def stability_limit(lattice: Lattice, mixing: str, contact: str, mass: float, damping: float = 1.0,
                    scheme: str = "half-step") -> float:
    """The largest stable time step for every material of the model on ``lattice``.

    ``half-step`` and ``second-order`` (LAMMPS's fix viscous): 2/omega_max, velocity Verlet's
    undamped limit (damping only shrinks the motion there). ``published``: the lagged viscous force
    makes the step unstable earlier, at about 0.7 of 2/omega_max for B = 1 (measured: the all-10
    packing loses atoms from 0.97 of 2/omega_max): the dt at which some mode in (0, omega_max]
    first amplifies, by bisection on the step's spectral radius.
    """
    import numpy as np
    w_max = top_frequency(lattice, mixing, contact, mass)
    limit = 2.0 / w_max
    if scheme != "published":
        return limit
    modes = w_max * np.linspace(0.005, 1.0, 400)
    lo, hi = 0.0, limit
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if np.max(lagged_damping_radius(mid, modes, damping, mass)) <= 1.0 + 1e-12:
            lo = mid
        else:
            hi = mid
    return lo


def validate(model: Model, lattice: Lattice, omegas: list[float] | None = None) -> None:
    """Refuse settings the simulation cannot honour, naming the option and the allowed range."""
    given = model
    for key, spec in SPECS.items():  # a Model built in code gets the checks its file or flags would
        spec.check(getattr(model, key), option(key))
    if model.amplitude >= lattice.diameter:
        raise InputError("--amplitude", f"must be below the disk diameter {lattice.diameter:.4g}, got {model.amplitude!r}")
    check_length(model, option)
    if model.linear_correction and model.damping_scheme == "published":
        raise InputError("--damping-scheme", "the linear correction needs half-step or second-order damping")
    dt = model.timestep(lattice)
    limit = stability_limit(lattice, model.mixing, model.contact, model.mass, model.damping, model.damping_scheme)
    if dt >= limit:
        why = ("2/omega_max" if model.damping_scheme != "published" else
               "where the published lagged damping amplifies a mode")
        raise InputError("--dt", f"must be below the velocity-Verlet stability limit {limit:.6g} ({why} of "
                                 f"the stiffest material, all k = 10, on this lattice), got {dt!r}")
    model = model.resolve(lattice)
    if model.steps < 100:
        raise InputError("--steps" if given.steps is not None else "--record",
                         f"with --settle give a run of at least 100 samples at dt = {dt:.6g}, got {model.steps}")
    if not 0 <= model.discard < 1 or model.steps - model.record_start() < 16:
        raise InputError("--discard", "must be in [0, 1) and leave at least 16 recorded samples")
    nyquist = math.pi / dt
    ext = model.for_omegas(lattice, [model.omega] + list(omegas or []))
    window = (ext.steps - ext.record_start()) * dt
    lowest = 2 * math.pi / window  # the first FFT bin; one whole period in the window
    for w in [model.omega] + list(omegas or []):
        if not math.isfinite(w) or w <= 0 or w >= nyquist:
            raise InputError("--omega", f"must be in (0, {nyquist:.6g}) (the Nyquist limit of dt = {dt:.6g}), got {w!r}")
        if w <= lowest:
            raise InputError("--omega", f"must be above {lowest:.6g}: the recorded window of {window:.4g} time "
                                        f"units must hold a whole period (lengthen --steps), got {w!r}")


def effective_mass(model: Model, lattice: Lattice) -> float:
    """The mass the MD integrates with.

    ``second-order``: fix viscous applies -B v^{n-1/2}; in Stormer form that is
    m (x^{n+1} - 2x^n + x^{n-1})/dt^2 + B (x^n - x^{n-1})/dt = F, whose backward difference makes
    the scheme solve (m - B dt/2) a = F - B v to O(dt^2). Integrating with m + B dt/2 cancels that
    first-order term exactly, for free. The drive is kinematic and the relaxation ends at the
    energy minimum, so the mass enters nowhere else.
    """
    if model.damping_scheme == "second-order":
        return model.mass + model.damping * model.timestep(lattice) / 2
    return model.mass


def relaxation_tolerance(model: Model, n: int) -> float:
    """The one relaxation criterion: a packing of n disks is relaxed when the sum of the |F|
    components is below this. For the published 30 disks it is the published FIRE's
    ``fire_ftol``; larger lattices keep it per disk (scaled by n/30), since a fixed bound would sit
    below the round-off of a large packing and never be met."""
    return model.fire_ftol * max(1.0, n / 30)


def fire_component_tolerance(model: Model, n: int) -> float:
    """The largest force component at which LAMMPS's FIRE stops. LAMMPS has no one-norm; a
    component bound of tolerance/60 implies the sum bound for the published 30 disks (60
    components), and is kept per disk for larger lattices (see ``relaxation_tolerance``)."""
    return relaxation_tolerance(model, n) / 60
