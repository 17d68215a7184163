"""The published lattice: positions, box, inflated diameter and default ports.

Index convention (REFERENCE.md): particle ``i = row*cols + col``, row 0 at the bottom wall.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

D0 = 0.1  # lattice spacing
DPHI = 0.1  # packing-fraction increment used to inflate the disks


# The box is periodic in x and both engines take the minimum image there, which counts a row
# neighbour once only if the box is wider than two diameters: at 2 columns (Lx = 0.2 < 2 D) LAMMPS
# would see both periodic images of the neighbour and the linear model one.
MIN_COLS = 3


@dataclass(frozen=True)
class Lattice:
    rows: int = 5
    cols: int = 6

    @property
    def n(self) -> int:
        return self.rows * self.cols

    @property
    def lx(self) -> float:
        return self.cols * D0

    # ly and the diameter are asked many times per evaluation: kept once computed (a frozen
    # dataclass's cached_property writes the instance's __dict__, not a field)
    @functools.cached_property
    def ly(self) -> float:
        return (self.rows - 1) * (math.sqrt(3) / 2) * D0 + D0

    @functools.cached_property
    def diameter(self) -> float:
        """Inflated diameter D = d0*sqrt(1 + dphi/phi0), the same for every disk."""
        phi0 = self.n * math.pi * D0**2 / 4 / (self.lx * self.ly)
        return D0 * math.sqrt(1 + DPHI / phi0)

    @property
    def default_source(self) -> int:
        return (self.cols + 1) // 2

    @property
    def default_output(self) -> int:
        return self.n - (self.cols + 1) // 2

    def positions(self) -> np.ndarray:
        """Unrelaxed lattice positions, shape ``[n, 2]`` (x, y)."""
        idx = np.arange(self.n)
        row, col = idx // self.cols, idx % self.cols
        x = col * D0 + 0.5 * D0 * (row % 2)
        y = row * (math.sqrt(3) / 2) * D0 + 0.5 * D0
        return np.column_stack([x, y])

    def wall_rows(self) -> np.ndarray:
        """Indices of the particles in the bottom and top rows (the ones that touch a wall)."""
        idx = np.arange(self.n)
        row = idx // self.cols
        return idx[(row == 0) | (row == self.rows - 1)]
