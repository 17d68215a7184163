"""Simultaneous polycomputation: both frequencies in ONE run per input case.

The source and the inputs carrying a 1 move as x = x_relaxed + A sin(w1 t) + A sin(w2 t) (+ ...
for more frequencies; input 2 keeps its phase on every term); an input carrying a 0 is held.
Each gate is read at its own frequency: the gain at w_j is the amplitude at w_j of the output
over the sum of the ports' amplitudes at w_j (same estimator as the separate evaluation, so the
ports' amplitudes at w_j are A up to the estimator's leakage from the other frequencies).

Engines:
* ``lammps``: the four cases as four stacked copies in one LAMMPS run (``render.Drive`` with
  ``extra_omegas``). Differences from the separate runs come from the contact nonlinearity (the
  ports move up to 2A, contacts can open) and from spectral leakage of one drive into the other's
  bins. The published FFT estimator leaks little between w = 10 and 20 (for the published best
  material simultaneous and separate gains differ by at most 2e-3 at w = 10 and 4e-3 at 20). The
  ``projection`` estimator fits whole periods of the frequency it reads only: reading w = 10 is
  clean of the w = 20 drive, but reading w = 20 over a window that is not whole periods of
  w = 10 is not (2e-2 for that material), so prefer ``fft`` here.
* ``linear``: by superposition the steady state of a sum of drives is the sum of the steady
  states, and the component at w_j of the output is exactly the response to the w_j drive, so
  the simultaneous gains equal the separate ones (the engine's own gains are returned).
"""
from __future__ import annotations

import time

import numpy as np

from granwork.md.engine import SimulationFailed
from granwork.evaluate import Evaluation
from granwork.measure.gains import amplitude
from granwork.system.material import Material
from granwork.system.model import Model
from granwork.md.render import Drive, case_amplitudes
from granwork.measure.score import CASES


def multi_port_signals(m: Material, model: Model, relaxed: np.ndarray, omegas, case: str,
                       start: int, stop: int) -> np.ndarray:
    """Prescribed x ``[3, stop-start]`` of source, input1, input2 under the summed drive."""
    a1, a2 = case_amplitudes(case, model.amplitude)
    phase = m.phase if m.phase is not None else model.phase
    t = model.timestep(m.lattice) * np.arange(start, stop)
    amp = np.array([model.amplitude, a1, a2])[:, None]
    ph = np.array([0.0, 0.0, phase])[:, None]
    idx = [m.source_index, m.input1, m.input2]
    return relaxed[idx, 0][:, None] + amp * sum(np.sin(w * t + ph) for w in omegas)


def simultaneous_gains(m: Material, model: Model, omegas, engine) -> tuple[dict[float, np.ndarray], np.ndarray]:
    """{omega: gains [4]} from one run per case carrying every omega, and relaxed ``[n, 2]``.
    Raises SimulationFailed on a bad run."""
    ws = [float(w) for w in omegas]
    if len(set(ws)) != len(ws):
        raise ValueError(f"the frequencies must differ, got {ws}")
    if getattr(engine, "name", "") == "linear":
        maps, relaxed = engine.gains(m, model, ws)
        return {w: maps[w][:, 0] for w in ws}, relaxed
    model = model.for_omegas(m.lattice, ws)  # the run the engine makes
    scene = tuple(Drive(c, ws[0], extra_omegas=ws[1:]) for c in CASES)
    run = engine.run_material(m, model, ws[:1], [m.output_index], scene=scene)
    start, stop, dt = model.record_start(), model.steps, run.dt
    out = {}
    for w in ws:
        g = []
        for c in CASES:
            ports = multi_port_signals(m, model, run.relaxed, ws, c, start, stop)
            x = run.cases[(ws[0], c)].x[0, start:stop]
            g.append(float(amplitude(x, model, dt, w, start) / amplitude(ports, model, dt, w, start).sum()))
        out[w] = np.array(g)
    if model.linear_correction:
        # the correction is linear in the drive, so by superposition the separate one applies
        from granwork.linear.discrete import correction
        for w, dg in correction(m, model, run.relaxed, ws, [m.output_index]).items():
            out[w] = out[w] + dg[:, 0]
    return out, run.relaxed


def evaluate_simultaneous(m: Material, model: Model, omegas, engine) -> Evaluation:
    """Like ``granwork.evaluate.evaluate`` but with every omega in one run per case.

    Returns an ``Evaluation`` (gains per omega, [4] in CASES order); a failed run is recorded as
    ``status="failed"`` with its reason, never raised. ``evaluation_record(ev, w)`` gives the
    usual JSON line for each omega.
    """
    t0 = time.perf_counter()
    try:
        gains, relaxed = simultaneous_gains(m, model, omegas, engine)
        for w, g in gains.items():
            if not np.all(np.isfinite(g)):
                raise SimulationFailed(f"non-finite gain at omega {w:g}")
    except SimulationFailed as err:
        return Evaluation("failed", str(err), seconds=time.perf_counter() - t0)
    return Evaluation("ok", None, gains, time.perf_counter() - t0, relaxed)
