"""``--engine linear``: gains from the frequency-domain steady state on the relaxed packing.

(K - omega^2 M + i omega B) u_free = -K_fp u_ports with K the analytic Hessian (granwork.linear.packing).
Exact for the linearised model: no time step, no transient, no spectral estimator; valid while
no contact opens (about A < 1.4e-3 for the published materials at omega 10 and 20).
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np

from granwork.linear import packing as linear
from granwork.system.material import Material
from granwork.system.model import Model


class LinearEngine:
    name = "linear"

    def __init__(self, cache_size: int = 512):
        # The relaxed packing depends on the stiffnesses only, not on the ports: a quarter of the
        # paper's mutations move an input, and their children reuse the parent's relaxation.
        self._relaxed: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self._cache_size = cache_size

    def relax(self, m: Material, model: Model) -> np.ndarray:
        key = (m.stiffness, m.rows, m.cols, model.mixing, model.contact)
        if key in self._relaxed:
            self._relaxed.move_to_end(key)
            return self._relaxed[key].copy()
        lat = m.lattice
        pos = linear.relax(lat.positions(), m.k, lat.diameter, lat.lx, lat.ly, model.mixing, model.contact)
        self._relaxed[key] = pos
        if len(self._relaxed) > self._cache_size:
            self._relaxed.popitem(last=False)
        return pos.copy()

    def gains(self, m: Material, model: Model, omegas: list[float],
              tracked: list[int] | None = None) -> tuple[dict[float, np.ndarray], np.ndarray]:
        """Same contract as ``LammpsEngine.gains``: ``{omega: [4, k]}`` and relaxed ``[n, 2]``."""
        lat = m.lattice
        pos = self.relax(m, model)
        if not np.all(np.isfinite(pos)):
            from granwork.md.engine import SimulationFailed
            raise SimulationFailed("linear relaxation gave non-finite positions")
        phase = m.phase if m.phase is not None else model.phase
        maps = linear.linear_gain_maps(pos, m.k, lat.diameter, lat.lx, lat.ly, m.source_index, m.input1,
                                       m.input2, np.asarray(omegas, dtype=float), model.amplitude, phase,
                                       model.damping, model.mass, model.mixing, model.contact)
        tracked = [m.output_index] if tracked is None else list(tracked)
        return {w: maps[j][:, tracked] for j, w in enumerate(omegas)}, pos
