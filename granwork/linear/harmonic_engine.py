"""``--engine harmonic``: the nonlinear periodic steady state by harmonic balance.

The linear engine's relaxation and contract (``granwork.linear.engine``), with each copy's phasor
at its drive frequency taken from the orbit of the continuous model (``granwork.linear.orbit``)
in place of the linear response: contacts that open during the drive are in the model. No time
step, no transient. Its error estimate (``Run.meta["error_estimate"]``) is the change of the
gains when the series is halved (H/2 harmonics on N/2 samples), measured to bound the error
against converged MD (docs/history/accuracy.md), plus ``FLOOR``.

One frequency per copy: a copy with extra frequencies or port noise (polycomputation drives, the
robustness analysis) is refused, and so is a copy whose Newton does not converge (past a fold
of the response, where also the rescues of ``harmonic.solve_cases`` find no orbit) or whose orbit
is unstable (``orbit.unstable``, or past a period doubling: the packing leaves it, and its gain is
no steady state), each with its reason.
"""
from __future__ import annotations

import time

import numpy as np

from granwork.errors import SimulationFailed
from granwork.linear import harmonic, orbit
from granwork.linear.engine import LinearEngine
from granwork.system.drive import Scene, extras, port_amplitudes
from granwork.system.material import Material
from granwork.system.model import Model
from granwork.system.state import Packing, Run, Trace

FLOOR = 5e-5  # what no run sees: the converged truth's own uncertainty (granwork.measure.errors.FLOOR)


class HarmonicEngine(LinearEngine):
    name = "harmonic"

    def __init__(self, harmonics: int = harmonic.HARMONICS, cache_size: int = 512):
        super().__init__(cache_size)
        self.harmonics = harmonics

    def drive(self, m: Material, model: Model, packing: Packing, scene: Scene, tracked: list[int]) -> Run:
        t0 = time.perf_counter()
        for item in scene:
            if any(extras(item)):
                raise SimulationFailed("the harmonic engine drives one frequency per copy, without noise "
                                       "(use --engine lammps)")
        run = super().drive(m, model, packing, scene, tracked)
        pos = packing.relaxed
        ports = {m.source_index, m.input1, m.input2}
        H = self.harmonics
        traces, est = [], {}
        for w in sorted({float(item[1]) for item in scene}):
            rows = [r for r, item in enumerate(scene) if float(item[1]) == w]
            cases = [scene[r][0] for r in rows]
            # the orbits whose linear response comes near opening a contact (orbit.on_orbit's rule)
            # with their stability checked (orbit._checked): the gain of an orbit the packing
            # leaves is no steady state (held4 #3 at omega 20, a flip: 2.8e-2 off the truth;
            # fold9012 #8, past a fold: 2.1e-2; both with estimates under 1e-3). Where no contact
            # opens the orbit is the damped linear response, stable.
            near = orbit.on_orbit(m, model, pos, tuple((c, w) for c in cases), "opening")
            opening = [c for c, ok in zip(cases, near) if ok]
            checked = orbit.items_orbits(m, model, pos, [(c, w) for c in opening], H,
                                         stability=True)  # first: it keeps the orbits it checks
            full = orbit.cases_orbits(m, model, pos, cases, w, H)
            half = orbit.cases_orbits(m, model, pos, cases, w, max(1, H // 2),
                                      samples=max(32, 8 * H) // 2)
            bad = [c for c, o in zip(cases + cases, full + half) if not o.converged]
            if bad:
                raise SimulationFailed(f"harmonic balance did not converge (case {bad[0]} at omega {w:g}; "
                                       "the drive may be past a fold of the periodic orbit: use --engine lammps)")
            for c, o in zip(opening, checked):
                if o.period != 1 or orbit.unstable(o):
                    how = ("through a period doubling" if o.period != 1
                           else f"(Floquet multiplier {o.multiplier:.3f})")
                    raise SimulationFailed(f"the periodic orbit of case {c} at omega {w:g} is unstable {how}: "
                                           "the packing leaves it (use --engine lammps)")
            worst = 0.0
            for r, c, o, oh in zip(rows, cases, full, half):
                z = run.traces[r].phasors[w].copy()
                for j, p in enumerate(tracked):
                    if p not in ports:
                        col = int(np.flatnonzero(o.free == 2 * p)[0])
                        z[j] = o.at_drive()[col]
                        denom = port_amplitudes(c, model.amplitude).sum()
                        g, gh = abs(z[j]) / denom, abs(oh.at_drive()[col]) / denom
                        worst = max(worst, abs(g - gh) / max(g, 0.1))
                traces.append((r, Trace(phasors={w: z})))
            est[w] = worst + FLOOR
        traces = [t for _, t in sorted(traces, key=lambda rt: rt[0])]
        meta = dict(run.meta, error_estimate=est)
        return Run(packing, tuple(scene), list(tracked), traces, model, time.perf_counter() - t0, meta=meta)

