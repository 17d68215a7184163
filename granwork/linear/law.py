"""The radial contact laws and their checks: energy and its first two derivatives of one contact,
shared by the general packing code (``granwork.linear.packing``) and the small-packing kernel
(``granwork.linear.dense``), which both import it (so neither imports the other at module level)."""
from __future__ import annotations

import numpy as np

from granwork.system.contact import LAWS, pair_stiffness, wca_eps_per_k  # noqa: F401  (re-exported)

CONTACTS = LAWS  # "lj-relaxed": the WCA law with epsilon matched at the relaxed separation
MIXINGS = ("published", "series")
_WCA_SIGMA_FACTOR = 2.0 ** (-1.0 / 6.0)  # sigma = cutoff / 2^(1/6): the cutoff is the LJ minimum
_BLOCK_A = np.array([0, 0, 1, 1])  # (xx, xy, yx, yy): row offset
_BLOCK_B = np.array([0, 1, 0, 1])  # and column offset of each entry of a 2x2 block


def _check(mixing: str, contact: str) -> None:
    if mixing not in MIXINGS:
        raise ValueError(f"mixing must be one of {MIXINGS}, got {mixing!r}")
    if contact not in CONTACTS:
        raise ValueError(f"contact must be one of {CONTACTS}, got {contact!r}")


def _wca_eps(k, contact: str, diameter: float):
    """WCA epsilon of contacts of stiffness ``k`` (any shape; contact.wca_eps_per_k)."""
    if contact == "lj":
        return k / 72.0  # as the touching match always was, bit for bit
    return k * wca_eps_per_k(contact, diameter)


def _radial(r: np.ndarray, cut: float, k: np.ndarray, contact: str, diameter: float | None = None):
    """Energy, dE/dr and d2E/dr2 of a contact at separation ``r`` (< ``cut``), stiffness ``k``.

    harmonic and lj have curvature k/cut^2 at r = cut, so they agree to first order at touching;
    lj-relaxed has it at the lattice spacing (contact.wca_eps_per_k), ``diameter`` the disks' D
    (the pairs' cut, twice the walls').
    """
    if contact == "harmonic":
        s = 1.0 - r / cut
        return 0.5 * k * s * s, -k * s / cut, np.broadcast_to(k / (cut * cut), np.shape(r))
    # WCA: 4 eps [(sigma/r)^12 - (sigma/r)^6] + eps, cut at its minimum; eps = k/72 gives
    # E''(cut) = 72 eps / cut^2 = k / cut^2.
    eps = _wca_eps(k, contact, cut if diameter is None else diameter)
    sr6 = (cut * _WCA_SIGMA_FACTOR / r) ** 6
    sr12 = sr6 * sr6
    e = 4.0 * eps * (sr12 - sr6) + eps
    de = 24.0 * eps * (sr6 - 2.0 * sr12) / r
    d2e = 4.0 * eps * (156.0 * sr12 - 42.0 * sr6) / (r * r)
    return e, de, d2e
