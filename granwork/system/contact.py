"""The contact law's stiffness mixing, shared by both engines.

A contact between disks i and j has stiffness k_ij: two springs in series, k_i k_j/(k_i + k_j),
except that the published code gives k_i itself to two equal disks (``mixing = "published"``),
a discontinuity kept so its gains are reproduced (``mixing = "series"`` removes it). The
energies of the contact laws are in ``granwork.linear.packing`` (numpy) and in the pair styles
that ``granwork.md.render`` writes (LAMMPS).

The WCA (``lj``) contact's epsilon is matched to the harmonic stiffness k_ij/D^2 at one
separation (``Model.lj_match``): at touching, r = D (epsilon = k/72), or at the relaxed one. For
the latter the separation is the closed form r = D0 (walls: d = D0/2), the lattice spacing: the
unrelaxed lattice is the exact relaxed packing of a uniform material (every contact at the strain
1 - D0/D, 5.2% on 5 x 6), and the mean over the contacts of a mixed one (measured on the two
published materials: mean strain 5.6% and 5.4%, spread 2% ... 10%). A per-material table would
make epsilon depend on the whole material; this keeps every contact energy linear in its k_ij, as
the stiffness gradient (``granwork.linear.gradient``) and the relaxation table
(``granwork.linear.start``) assume.
"""
from __future__ import annotations

import numpy as np

from granwork.system.geometry import D0

MIXINGS = ("published", "series")
LJ_MATCHES = ("touching", "relaxed")
# contact laws of the numpy engines: Model.contact, with "lj" split by Model.lj_match
LAWS = ("harmonic", "lj", "lj-relaxed")


def law(model) -> str:
    """The numpy contact law of ``model`` (``Model.contact``, refined by ``Model.lj_match``)."""
    if model.contact == "lj" and model.lj_match == "relaxed":
        return "lj-relaxed"
    return model.contact


def wca_eps_per_k(contact: str, diameter: float) -> float:
    """WCA epsilon / k of ``contact`` ("lj" or "lj-relaxed"), pairs and walls alike.

    E = eps (x^-12 - 2 x^-6 + 1), x = r / cut, has E'' = eps (156 x^-14 - 84 x^-8) / cut^2; equal
    to k / cut^2 at x = 1 (touching: eps = k/72) or at x = D0/D (pairs: r = D0 of cut D; walls:
    d = D0/2 of cut D/2)."""
    if contact == "lj":
        return 1.0 / 72.0
    if contact != "lj-relaxed":
        raise ValueError(f"no WCA epsilon for contact {contact!r}")
    x = D0 / diameter
    if not 0 < x <= 1:
        raise ValueError(f"the relaxed lj match needs diameter >= {D0}, got {diameter}")
    return 1.0 / (156.0 * x ** -14 - 84.0 * x ** -8)


def pair_stiffness(ki, kj, mixing: str = "published"):
    """Contact stiffness k_ij of the pairs, same shape as ``ki``/``kj`` (floats give a float)."""
    ki_a = np.asarray(ki, float)
    kj_a = np.asarray(kj, float)
    kij = ki_a * kj_a / (ki_a + kj_a)
    if mixing == "published":
        kij = np.where(ki_a == kj_a, ki_a, kij)
    elif mixing != "series":
        raise ValueError(f"mixing must be one of {MIXINGS}, got {mixing!r}")
    return float(kij) if kij.ndim == 0 else kij
