"""Gains, fitness and NAND-ness of one material against the drive frequency (the paper's Fig. 7).

All frequencies come from one relaxation: ``granwork.evaluation.engine_gains`` with the whole list (the LAMMPS
engine runs them as stacked copies, split into as few runs as LAMMPS's group limit allows).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from granwork.evaluation import engine_gains
from granwork.system.material import Material
from granwork.system.model import Model
from granwork.measure.score import gate_fitness, nandness


@dataclass
class Sweep:
    omegas: np.ndarray  # [k]
    gains: np.ndarray  # [k, 4] CASES order
    fitness: np.ndarray  # [k] published F on rounded gains
    nandness: np.ndarray  # [k] M = G00 G01 G10 / G11 on rounded gains (inf where G11 rounds to 0)
    relaxed: np.ndarray  # [n, 2]


def sweep(m: Material, model: Model, omegas, engine) -> Sweep:
    ws = [float(w) for w in omegas]
    maps, relaxed = engine_gains(engine, m, model, ws)
    g = np.array([maps[w][:, 0] for w in ws])
    dec = model.rounding
    return Sweep(np.array(ws), g, np.array([gate_fitness(x, "nand", dec) for x in g]),
                 np.array([nandness(x, dec) for x in g]), relaxed)


def peaks(values: np.ndarray, min_prominence: float = 0.0, log: bool = False) -> np.ndarray:
    """Indices of the local maxima of ``values`` ``[k]`` (plateaus give their middle; an infinite
    value counts as larger than every finite one; the ends count when above their one neighbour).

    ``min_prominence``: how far a peak must stand above the higher of its two surrounding minima
    (in decades when ``log``; non-positive values are then ignored)."""
    v = np.asarray(values, float)
    if log:
        with np.errstate(divide="ignore", invalid="ignore"):
            v = np.where(v > 0, np.log10(np.where(v > 0, v, 1.0)), np.nan)
            v = np.where(np.isposinf(np.asarray(values, float)), np.inf, v)
    if v.size < 2:
        return np.arange(v.size)
    finite = v[np.isfinite(v)]
    top = (finite.max() if finite.size else 0.0)
    w = np.where(np.isposinf(v), top + 1 + abs(top), np.where(np.isnan(v), -np.inf, v))
    padded = np.concatenate([[-np.inf], w, [-np.inf]])
    from scipy.signal import find_peaks
    idx, _ = find_peaks(padded, prominence=min_prominence if min_prominence > 0 else None)
    return idx - 1
