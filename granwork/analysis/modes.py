"""Normal-mode spectrum of the relaxed packing and its largest gap.

Two independent routes to the dynamical matrix D = M^-1/2 H M^-1/2 (H the Hessian of the
potential energy, 2 DOFs per disk, walls included):

* ``analytic``: ``granwork.linear.packing.hessian`` at the relaxed positions (exact derivatives).
* ``lammps``: the PHONON package's ``dynamical_matrix`` command on the relaxed LAMMPS state
  (central finite differences of LAMMPS's own forces, pair and wall fixes; its text output
  carries 8 decimals).

Frequencies are sqrt of D's eigenvalues, sign kept (an unstable direction shows as negative).
As the published analysis does, the gap search skips the zero modes (omega <= 1e-4: the free
x translation of the periodic box) and reports the largest difference of consecutive frequencies.
"""
from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass

import numpy as np

from granwork.linear import packing as linear
from granwork.errors import SimulationFailed
from granwork.system.material import Material
from granwork.system.model import Model
from granwork.system.contact import law as contact_law

ZERO_MODE = 1e-4
SOURCES = ("analytic", "lammps")


@dataclass
class Spectrum:
    source: str  # "analytic" or "lammps"
    omegas: np.ndarray  # [f] sorted mode frequencies
    relaxed: np.ndarray  # [n, 2]
    held: tuple[int, ...]  # particles whose DOFs were removed (held ports), empty for none

    @property
    def gap(self) -> tuple[float, float, int]:
        return largest_gap(self.omegas)


def largest_gap(omegas: np.ndarray, zero: float = ZERO_MODE) -> tuple[float, float, int]:
    """(omega_low, omega_high, index of omega_low in ``omegas``) of the widest gap above ``zero``."""
    w = np.sort(np.asarray(omegas, float))
    first = int(np.searchsorted(w, zero, side="right"))
    if w.size - first < 2:
        raise ValueError("fewer than two non-zero modes: no gap")
    d = np.diff(w[first:])
    i = int(np.argmax(d))
    return float(w[first + i]), float(w[first + i + 1]), first + i


def _free(n: int, held) -> np.ndarray:
    mask = np.ones(n, bool)
    mask[list(held)] = False
    return mask


def analytic_matrix(m: Material, model: Model, relaxed: np.ndarray) -> np.ndarray:
    """Mass-weighted Hessian ``[2n, 2n]`` at ``relaxed`` (DOFs x0, y0, x1, ...)."""
    lat = m.lattice
    H = linear.hessian(relaxed, m.k, lat.diameter, lat.lx, lat.ly, model.mixing, contact_law(model))
    return H / model.mass


def lammps_matrix(m: Material, model: Model, engine) -> tuple[np.ndarray, np.ndarray]:
    """LAMMPS's dynamical matrix ``[2n, 2n]`` (z dropped) of the relaxed packing, and the
    relaxed positions ``[n, 2]``. ``engine`` is a ``LammpsEngine``; its instance is used as is."""
    packing = engine.relax(m, model)  # leaves the instance on the relaxed state
    lmp = engine.lmp
    if not lmp.has_style("command", "dynamical_matrix"):
        raise SimulationFailed("this LAMMPS has no PHONON package (dynamical_matrix)")
    fd, path = tempfile.mkstemp(prefix="granwork-dynmat-", suffix=".dat")
    os.close(fd)
    try:
        # displacement 1e-6 (a 1e-5 fraction of the overlaps): truncation and round-off both ~1e-8 relative
        engine._commands(f"dynamical_matrix all regular 1e-6 file {path} binary no")
        values = np.array(open(path).read().split(), dtype=float)
    finally:
        os.unlink(path)
    n = m.n
    if values.size != 9 * n * n:
        raise SimulationFailed(f"dynamical_matrix wrote {values.size} numbers, expected {9 * n * n}")
    D = values.reshape(3 * n, 3 * n)
    keep = np.array([[3 * i, 3 * i + 1] for i in range(n)]).ravel()
    return D[np.ix_(keep, keep)], packing.relaxed


def modes(m: Material, model: Model, engine, source: str = "analytic", held=()) -> Spectrum:
    """Mode frequencies of the relaxed packing from ``source``; ``held`` particles' DOFs removed.

    The relaxation is the engine's (LAMMPS FIRE or the linear engine's Newton), so ``analytic``
    with the LAMMPS engine is the exact Hessian at LAMMPS's relaxed state.
    """
    held = tuple(sorted(int(i) for i in held))
    if source == "lammps":
        if getattr(engine, "name", "") != "lammps":
            raise ValueError("the LAMMPS dynamical matrix needs --engine lammps")
        D, relaxed = lammps_matrix(m, model, engine)
    elif source == "analytic":
        relaxed = engine.relax(m, model).relaxed
        D = analytic_matrix(m, model, relaxed)
    else:
        raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
    D = 0.5 * (D + D.T)  # LAMMPS's finite differences are symmetric to ~1e-8 only
    w = linear.normal_modes(D, 1.0, _free(m.n, held))
    return Spectrum(source, w, relaxed, held)
