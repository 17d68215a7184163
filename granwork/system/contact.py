"""The contact law's stiffness mixing, shared by both engines.

A contact between disks i and j has stiffness k_ij: two springs in series, k_i k_j/(k_i + k_j),
except that the published code gives k_i itself to two equal disks (``mixing = "published"``),
a discontinuity kept so its gains are reproduced (``mixing = "series"`` removes it). The
energies of the contact laws are in ``granwork.linear.packing`` (numpy) and in the pair styles
that ``granwork.md.render`` writes (LAMMPS).
"""
from __future__ import annotations

import numpy as np

MIXINGS = ("published", "series")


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
