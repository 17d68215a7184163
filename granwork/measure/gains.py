"""A driven run -> the gains of a material: the one path every command takes.

The gain of case ab is out/(src + in1 + in2), each the amplitude at omega of that particle's x
(the source in the denominator, as published). The ports' signals are known exactly (kinematic
drive), so only the tracked particles are recorded; a time series is read with the model's
estimator (``spectral``), the ports through the same estimator on their prescribed signals, as
the published code does; an exact phasor (the linear engine) is read as its modulus over the
drive amplitudes. Where the model asks for it (``linear_correction``), a run of the discretised
equations (MD) gets G_linear - G_linear,discrete added (``granwork.linear.discrete``).
"""
from __future__ import annotations

import functools

import numpy as np

from granwork.linear import discrete
from granwork.measure import spectral
from granwork.system.drive import CASES, drive_omegas, extras, port_amplitudes, port_signals, scene_omegas
from granwork.system.material import Material
from granwork.system.model import Model
from granwork.system.state import Run


def amplitude(signals: np.ndarray, model: Model, dt: float, omega: float, start: int) -> np.ndarray:
    """Amplitude at omega of signals ``[..., n]`` sampled from step ``start``: ``[...]``."""
    if model.spectral == "fft":
        return spectral.fft_amplitude(signals, dt, omega)
    return spectral.projection_amplitude(signals, dt, omega, t0=start * dt)


def gains_from_signals(out: np.ndarray, ports: np.ndarray, model: Model, dt: float, omega: float,
                       start: int) -> np.ndarray:
    """out ``[..., n]`` and ports ``[3, n]`` over the recorded window -> gains ``[...]``."""
    return amplitude(out, model, dt, omega, start) / amplitude(ports, model, dt, omega, start).sum()


def driven_items(scene, omegas) -> list | None:
    """The (case, omega) pairs of ``omegas`` that ``scene`` drives, None where it drives all four
    cases at each of them."""
    first = _first_items(scene)
    items = [(c, float(w)) for w in omegas for c in CASES if (c, float(w)) in first]
    return None if len(items) == len(CASES) * len(omegas) else items


def _first_items(scene) -> dict:
    """{(case, omega): the first copy of ``scene`` driving that case at that omega (alone or with
    other frequencies)}."""
    first: dict = {}
    for r, item in enumerate(scene):
        for w in drive_omegas(item):
            first.setdefault((item[0], w), r)
    return first


@functools.lru_cache(maxsize=64)
def _drive_sum(case: str, amplitude: float) -> float:
    """The gain's denominator: the drive amplitudes of (source, input1, input2) in ``case``,
    summed as numpy sums them (a numpy float, the same number every time)."""
    return port_amplitudes(case, amplitude).sum()


@functools.lru_cache(maxsize=64)
def _drive_sums(amplitude: float) -> np.ndarray:
    """``_drive_sum`` of every case, ``[4, 1]`` (read-only)."""
    out = np.array([[_drive_sum(c, amplitude)] for c in CASES])
    out.setflags(write=False)
    return out


def gains(m: Material, run: Run, omegas=None) -> dict[float, np.ndarray]:
    """Gains ``{omega: [4, k]}`` (CASES order, k tracked particles) read from ``run`` at each of
    ``omegas`` (default: every driven frequency): the run's own gains plus the model's correction
    (``gain_parts``)."""
    raw, correction = gain_parts(m, run, omegas)
    return {w: raw[w] + correction[w] if correction else raw[w] for w in raw}


def gain_parts(m: Material, run: Run, omegas=None, partial: bool = False) -> tuple[dict[float, np.ndarray], dict | None]:
    """(the gains as the run shows them ``{omega: [4, k]}``, the linear time-step correction to add
    ``{omega: [4, k]}`` or None where the model applies none). Case ab at omega is read from the
    first copy of the scene that drives case ab at omega (alone or with other frequencies).
    A case no copy drives raises ValueError, or with ``partial`` (a re-run of some of the cases,
    ``granwork.adaptive.measure``) gets nan gains and the linear correction."""
    model = run.model
    ws = scene_omegas(run.scene) if omegas is None else [float(w) for w in omegas]
    first = _first_items(run.scene)
    series = None  # (dt, start, stop, phase, ports) for a time series, made once when one comes
    out, corrected = {}, False
    for w in ws:
        copies = [first.get((c, w)) for c in CASES]
        if None in copies and not partial:
            c = CASES[copies.index(None)]
            raise ValueError(f"the run has no copy driving case {c} at omega {w:g}")
        traces = [None if r is None else run.traces[r] for r in copies]
        if None not in copies and all(t.phasors is not None and not extras(run.scene[r])[1] for r, t in zip(copies, traces)):
            # exact phasors: each gain its modulus over the case's drive (element-wise, as case by case)
            out[w] = np.abs(np.array([t.phasors[w] for t in traces])) / _drive_sums(model.amplitude)
            continue
        rows = []
        for c, r, trace in zip(CASES, copies, traces):
            if r is None:  # partial: a case this run did not drive
                rows.append(np.full(len(run.tracked), np.nan))
                continue
            item = run.scene[r]
            if trace.phasors is not None and not extras(item)[1]:
                rows.append(np.abs(trace.phasors[w]) / _drive_sum(c, model.amplitude))
                continue
            if series is None:
                phase = m.phase if m.phase is not None else model.phase
                series = (model.timestep(m.lattice), model.record_start(), model.steps, phase,
                          [m.source_index, m.input1, m.input2])
            dt, start, stop, phase, idx = series
            ports = port_signals(idx, run.relaxed[idx, 0], item, model.amplitude, phase, dt, start, stop)
            rows.append(gains_from_signals(trace.x[:, start:stop], ports, model, dt, w, start))
            corrected |= trace.discrete
        out[w] = np.array(rows)
    if not (model.linear_correction and corrected):
        return out, None
    if model.orbit_warm_start and not any(any(extras(item)) for item in run.scene):
        # the copies started on their nonlinear orbit get its nonlinear correction (of a run of
        # some cases, those cases': no orbit is solved for the others)
        from granwork.linear import orbit
        return out, orbit.correction(m, model, run.relaxed, ws, run.tracked, items=driven_items(run.scene, ws))[0]
    # linear in the drive: by superposition the separate-drive correction applies to every copy
    return out, discrete.correction(m, model, run.relaxed, ws, run.tracked)
