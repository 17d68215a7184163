"""Gains to fitness: truth tables of logic gates, the published fitness and NAND-ness.

Case order everywhere: ``CASES = ("00", "01", "10", "11")`` (input1 bit, input2 bit).
"""
from __future__ import annotations

import numpy as np

CASES = ("00", "01", "10", "11")
GATES = {
    "nand": (1, 1, 1, 0),
    "and": (0, 0, 0, 1),
    "or": (0, 1, 1, 1),
    "nor": (1, 0, 0, 0),
    "xor": (0, 1, 1, 0),
    "xnor": (1, 0, 0, 1),
}
WORST = 1e9  # the fitness of a material that failed: worse than any real one


def rounded(gains: np.ndarray, decimals: int | None) -> np.ndarray:
    g = np.asarray(gains, dtype=float)
    return g if decimals is None else np.round(g, decimals)


def gate_fitness(gains: np.ndarray, gate: str = "nand", decimals: int | None = 2) -> float:
    """Worst-case distance to the gate's truth table, ``max |t_ab - G_ab|`` over the cases.

    gains ``[4]`` in CASES order; for NAND this is the published F = max(|1-G00|, |1-G01|, |1-G10|, |G11|)
    on gains rounded to ``decimals`` first, as published.
    """
    g = rounded(gains, decimals)
    if not np.all(np.isfinite(g)):
        return WORST
    f = float(np.max(np.abs(np.asarray(GATES[gate], dtype=float) - g)))
    # 1 - 0.85 is 0.15000000000000002 in binary; the rounded gains make F exact to `decimals`.
    return f if decimals is None else round(f, decimals)


def nandness(gains: np.ndarray, decimals: int | None = 2) -> float:
    """Paper eq. 3, M = G00*G01*G10/G11 on rounded gains (inf when G11 rounds to 0)."""
    g = rounded(gains, decimals)
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(g[0] * g[1] * g[2] / g[3])
