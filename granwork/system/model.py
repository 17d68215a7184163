"""The simulated model and its numerical settings, with named fidelity presets.

``Model`` holds everything that is not the material: contact law, stiffness mixing, drive,
damping, integrator settings and the spectral estimator. ``FIDELITIES`` maps a preset name to
settings; ``published`` reproduces the published simulator (REFERENCE.md) exactly.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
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


@dataclass(frozen=True)
class Model:
    contact: str = "harmonic"
    mixing: str = "published"
    damping_scheme: str = "published"
    spectral: str = "fft"
    omega: float = 10.0  # angular drive frequency, rad per time unit
    amplitude: float = 1e-3
    phase: float = 0.0  # phase of input 2 against input 1 and the source, radians
    damping: float = 1.0  # B in -B v
    mass: float = 1.0
    dt_ratio: float = 40.0  # dt = D / dt_ratio, unless dt is given
    dt: float | None = None
    steps: int = 10_000  # samples of the run, step 0 included (the published 1e4)
    discard: float = 0.5  # leading fraction of the samples dropped as transient
    rounding: int | None = 2  # decimals the gains are rounded to before scoring (None: none)
    fire_ftol: float = 1e-11  # relaxation stops when sum |F components| < fire_ftol (published)
    warm_start: bool = False  # start the driven run on the linear steady state (granwork.linear.warmstart)
    linear_correction: bool = False  # add G_linear - G_linear,discrete to MD gains (granwork.linear.discrete)
    min_periods: float = 0.0  # lengthen the recorded window to this many periods of the lowest omega

    def timestep(self, lattice: Lattice) -> float:
        return self.dt if self.dt is not None else lattice.diameter / self.dt_ratio

    def record_start(self) -> int:
        return int(round(self.steps * self.discard))

    def for_omegas(self, lattice: Lattice, omegas) -> "Model":
        """This model with the run lengthened, if needed, so that the recorded window holds
        ``min_periods`` periods of the lowest of ``omegas`` (the settle time stays)."""
        if not self.min_periods or not omegas:
            return self
        dt = self.timestep(lattice)
        start = self.record_start()
        need = math.ceil(self.min_periods * 2 * math.pi / (min(omegas) * dt))
        if self.steps - start >= need:
            return self
        steps = start + need
        return replace(self, steps=steps, discard=start / steps)

    def to_dict(self) -> dict:
        return asdict(self)


FIDELITIES: dict[str, dict] = {
    # exactly the published simulator's settings (REFERENCE.md); reproduces its numbers to 1e-6
    "published": {},
    # chosen from `granwork bench accuracy` (README, "Accuracy"): worst gain error <= 8e-4 of the
    # converged model over the linear-regime materials at omega 10 and 20, at a quarter of the
    # published steps. Second-order damping at the published dt, a start on the discrete linear
    # steady state, 4 time units settled, 2 fitted over whole periods, the linear part of the
    # time-step error removed.
    "accurate": dict(damping_scheme="second-order", dt_ratio=40.0, warm_start=True, linear_correction=True,
                     steps=2275, discard=1516 / 2275, spectral="projection", min_periods=2.0),
    # the definition of truth: second-order at D/640 from rest, 40 time units with 28 settled
    "converged": dict(damping_scheme="second-order", dt_ratio=640.0, steps=242_601, discard=0.7,
                      spectral="projection"),
}
DEFAULT_FIDELITY = "accurate"


def model_for(fidelity: str = DEFAULT_FIDELITY, **overrides) -> Model:
    """The preset ``fidelity`` with explicit overrides (``None`` values are ignored)."""
    if fidelity not in FIDELITIES:
        raise InputError("--fidelity", f"must be one of {', '.join(FIDELITIES)}, got {fidelity!r}")
    settings = dict(FIDELITIES[fidelity])
    settings.update({k: v for k, v in overrides.items() if v is not None})
    return replace(Model(), **settings)


@lru_cache(maxsize=64)
def stability_limit(lattice: Lattice, mixing: str, contact: str, mass: float) -> float:
    """2/omega_max of the all-10 material on ``lattice``: no material of the model has a stiffer
    contact, so a time step below this is stable for every one (the ports held, as when driven)."""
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
    return 2.0 / math.sqrt(lam / mass)


def validate(model: Model, lattice: Lattice, omegas: list[float] | None = None) -> None:
    """Refuse settings the simulation cannot honour, naming the option and the allowed range."""
    if model.contact not in CONTACTS:
        raise InputError("--contact", f"must be one of {', '.join(CONTACTS)}")
    if model.mixing not in MIXINGS:
        raise InputError("--mixing", f"must be one of {', '.join(MIXINGS)}")
    if model.damping_scheme not in DAMPING_SCHEMES:
        raise InputError("--damping-scheme", f"must be one of {', '.join(DAMPING_SCHEMES)}")
    if model.spectral not in SPECTRAL:
        raise InputError("--spectral", f"must be one of {', '.join(SPECTRAL)}")
    for name, value in (("--amplitude", model.amplitude), ("--damping", model.damping),
                        ("--mass", model.mass), ("--dt-ratio", model.dt_ratio)):
        if not math.isfinite(value) or value <= 0:
            raise InputError(name, f"must be a finite number > 0, got {value!r}")
    if model.amplitude >= lattice.diameter:
        raise InputError("--amplitude", f"must be below the disk diameter {lattice.diameter:.4g}, got {model.amplitude!r}")
    if model.dt is not None and (not math.isfinite(model.dt) or model.dt <= 0):
        raise InputError("--dt", f"must be a finite number > 0, got {model.dt!r}")
    if not math.isfinite(model.phase):
        raise InputError("--phase", f"must be a finite number, got {model.phase!r}")
    if model.linear_correction and model.damping_scheme == "published":
        raise InputError("--damping-scheme", "the linear correction needs half-step or second-order damping")
    if model.steps < 100:
        raise InputError("--steps", f"must be an integer >= 100, got {model.steps!r}")
    if not 0 <= model.discard < 1 or model.steps - model.record_start() < 16:
        raise InputError("--discard", "must be in [0, 1) and leave at least 16 recorded samples")
    dt = model.timestep(lattice)
    limit = stability_limit(lattice, model.mixing, model.contact, model.mass)
    if dt >= limit:
        raise InputError("--dt", f"must be below the velocity-Verlet stability limit {limit:.6g} (2/omega_max of "
                                 f"the stiffest material, all k = 10, on this lattice), got {dt!r}")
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
