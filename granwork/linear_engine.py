"""``--engine linear``: gains from the frequency-domain steady state on the relaxed packing.

(K - omega^2 M + i omega B) u_free = -K_fp u_ports with K the analytic Hessian (granwork.linear).
Exact for the linearised model: no time step, no transient, no spectral estimator; valid while
no contact opens (about A < 1.4e-3 for the published materials at omega 10 and 20).

Relaxed packings are cached by stiffness vector (they do not depend on the ports). With
``warm_start=True`` a stiffness vector not in the cache is relaxed by Newton from the cached packing
of the nearest cached stiffness vector (L1 distance): in an evolution a child differs from its
parent in one stiffness, and its relaxation is then about 2 Newton steps instead of 4 from the
lattice. Warm and cold starts converge to the same minimum to within the relaxation tolerance
(gains to ~1e-12 relative, tests/test_linear_engine.py), but not to the same last bits: the result
then depends on what this process evaluated before, so runs with ``--workers N`` would differ from
serial ones in the last digits. That is why it is off by default.
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np

from . import linear
from .material import Material
from .model import Model


class LinearEngine:
    name = "linear"

    def __init__(self, cache_size: int = 512, warm_start: bool = False, warm_max_l1: float = 2.0):
        # The relaxed packing depends on the stiffnesses only, not on the ports: a quarter of the
        # paper's mutations move an input, and their children reuse the parent's relaxation.
        self._relaxed: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self._cache_size = cache_size
        self.warm_start = warm_start
        # a start further than this (sum of |k - k_cached|) is no better than the lattice
        self.warm_max_l1 = warm_max_l1
        # the stiffness vectors of the cached packings, one row per slot, for the nearest-start search
        self._k = np.zeros((0, 0))
        self._slot_group = np.zeros(0, dtype=np.int64)  # -1: free slot
        self._slot_key: list[tuple | None] = []
        self._slot: dict[tuple, int] = {}
        self._groups: dict[tuple, int] = {}  # (rows, cols, mixing, contact) -> small int
        self.stats = {"cached": 0, "warm": 0, "cold": 0, "warm_failed": 0}

    def _nearest(self, group: tuple, k: np.ndarray) -> np.ndarray | None:
        """The cached packing of the stiffness vector nearest ``k`` (L1) in the same lattice and
        contact law, or None when there is none within ``warm_max_l1``."""
        g = self._groups.get(group)
        if g is None or self._k.shape[1] != len(k):
            return None
        d = np.abs(self._k - k).sum(axis=1)
        d[self._slot_group != g] = np.inf
        j = int(np.argmin(d))
        if not d[j] <= self.warm_max_l1:
            return None
        return self._relaxed[self._slot_key[j]]

    def _store(self, key: tuple, k: np.ndarray, pos: np.ndarray) -> None:
        if self._k.shape[1] != len(k):  # another number of disks: a new stiffness table
            self._k = np.zeros((self._cache_size + 1, len(k)))
            self._slot_group = np.full(self._cache_size + 1, -1, dtype=np.int64)
            self._slot_key = [None] * (self._cache_size + 1)
            self._slot.clear()
            self._relaxed.clear()
        g = self._groups.setdefault(key[1:], len(self._groups))
        slot = int(np.argmin(self._slot_group >= 0))  # a free one (there is always one)
        self._k[slot], self._slot_group[slot], self._slot_key[slot] = k, g, key
        self._slot[key] = slot
        self._relaxed[key] = pos
        if len(self._relaxed) > self._cache_size:
            old, _ = self._relaxed.popitem(last=False)
            free = self._slot.pop(old)
            self._slot_group[free], self._slot_key[free] = -1, None

    def relax(self, m: Material, model: Model) -> np.ndarray:
        key = (m.stiffness, m.rows, m.cols, model.mixing, model.contact)
        if key in self._relaxed:
            self._relaxed.move_to_end(key)
            self.stats["cached"] += 1
            return self._relaxed[key].copy()
        lat = m.lattice
        k = m.k
        pos = None
        start = self._nearest(key[1:], k) if self.warm_start else None
        if start is not None:
            try:
                pos = linear.relax(start, k, lat.diameter, lat.lx, lat.ly, model.mixing, model.contact,
                                   method="newton")
                self.stats["warm"] += 1
            except RuntimeError:  # left the convex basin: the lattice start decides, as without warm starts
                self.stats["warm_failed"] += 1
        if pos is None:
            pos = linear.relax(lat.positions(), k, lat.diameter, lat.lx, lat.ly, model.mixing, model.contact)
            self.stats["cold"] += 1
        self._store(key, k, pos)
        return pos.copy()

    def gains(self, m: Material, model: Model, omegas: list[float],
              tracked: list[int] | None = None) -> tuple[dict[float, np.ndarray], np.ndarray]:
        """Same contract as ``LammpsEngine.gains``: ``{omega: [4, k]}`` and relaxed ``[n, 2]``."""
        lat = m.lattice
        pos = self.relax(m, model)
        if not np.all(np.isfinite(pos)):
            from .engine import SimulationFailed
            raise SimulationFailed("linear relaxation gave non-finite positions")
        phase = m.phase if m.phase is not None else model.phase
        maps = linear.linear_gain_maps(pos, m.k, lat.diameter, lat.lx, lat.ly, m.source_index, m.input1,
                                       m.input2, np.asarray(omegas, dtype=float), model.amplitude, phase,
                                       model.damping, model.mass, model.mixing, model.contact)
        tracked = [m.output_index] if tracked is None else list(tracked)
        return {w: maps[j][:, tracked] for j, w in enumerate(omegas)}, pos
