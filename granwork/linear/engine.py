"""``--engine linear``: the frequency-domain steady state on the relaxed packing.

(K - omega^2 M + i omega B) u_free = -K_fp u_ports with K the analytic Hessian
(``granwork.linear.packing``). Exact for the linearised model: no time step, no transient, no
spectral estimator; valid while no contact opens (about A < 1.4e-3 for the published materials
at omega 10 and 20). Same contract as the LAMMPS engine (``granwork.system.state``): a scene
copy's trace is the exact phasor at each frequency of its drive (superposition: a summed drive's
response at w_j is the response to the w_j term), or, with noise on the ports, the time series
of the steady state plus the causal linear response to the noise.

Cost (5 x 6): the relaxation starts from a genome-determined prediction (granwork.linear.start)
and runs on the small-packing kernel (granwork.linear.dense); the drive reuses the relaxation's
Hessian and contacts. A caller holding many materials (a generation) can ``prefetch`` them: one
batched relaxation (granwork.linear.batch) and, given the frequencies, their drives solved together
(granwork.linear.drive_batch), bit for bit the single ones.
"""
from __future__ import annotations

import functools
import time
from collections import OrderedDict

import numpy as np

from granwork.errors import SimulationFailed
from granwork.linear import batch, dense, drive_batch, packing as linear, start
from granwork.system.geometry import Lattice
from granwork.system.drive import CASES, Scene, drive_omegas, extras, port_amplitudes, scene_omegas
from granwork.system.material import Material
from granwork.system.model import Model, relaxation_tolerance
from granwork.system.state import Packing, Run, Trace
from granwork.system.contact import law as contact_law


PREFETCH_BATCH = 50  # a batch of materials is relaxed this many at a time (evaluate --batch, bench)
POINT_CACHE = 128  # small-packing points kept (about 50 KB each at 5 x 6) ...
POINT_CACHE_BYTES = 16 << 20  # ... within this (a point is about 56 n^2 bytes: 0.56 MB at 10 x 10)


def prefetch_pairs(engine, pairs) -> None:
    """``engine.prefetch`` of ``(material, model)`` pairs, or ``(material, model, omegas)``
    triples (their drives at those frequencies done together too), one call per model and omegas
    (a batch may mix models: each material file can carry its own). Bit for bit what each
    evaluation gives alone."""
    groups: dict = {}
    for m, model, *omegas in pairs:
        ws = tuple(omegas[0]) if omegas and omegas[0] else None
        groups.setdefault((model, ws), []).append(m)
    for (model, ws), mats in groups.items():
        engine.prefetch(mats, model) if ws is None else engine.prefetch(mats, model, ws)


class LinearEngine:
    name = "linear"

    def __init__(self, cache_size: int = 512):
        # The relaxed packing depends on the stiffnesses only, not on the ports: a quarter of the
        # paper's mutations move an input, and their children reuse the parent's relaxation.
        self._relaxed: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self._cache_size = cache_size
        # the small-packing kernel's state at the last relaxed packing (granwork.linear.dense):
        # drive() then has its Hessian and contacts without recomputing them
        self._point: tuple | None = None
        self._prefetched: dict = {}  # key -> that point, for the packings prefetch() relaxed
        # key -> the point at that key's relaxed packing, the last few: a child whose mutation
        # moved a port (or a genome met again) reuses its relaxation and, with this, its Hessian
        # and contacts (rebuilding them was a quarter of the evaluations of a mutation chain)
        self._points: OrderedDict[tuple, object] = OrderedDict()
        # drive key -> (the point it was solved at, u [n_omega, 4, n, 2], opening amplitudes
        # [n_omega, 4]) for the materials of the last prefetch given omegas (granwork.linear.drive_batch)
        self._driven: dict = {}

    @staticmethod
    def _key(m: Material, model: Model) -> tuple:
        return (m.stiffness, m.rows, m.cols, model.mixing, contact_law(model), model.fire_ftol)

    def prefetch(self, materials, model: Model, omegas=None) -> int:
        """Relax ``materials`` together (granwork.linear.batch) into this engine's cache, so that
        their ``relax`` calls are cache hits; returns how many were relaxed. The packings are bit
        for bit those ``relax`` computes alone (same start, same Newton), so a caller may batch
        any way it likes (a generation, a worker's share) without changing a result. Only what
        the batch can do is taken (harmonic contacts, small lattices, Newton converging from the
        predicted start); ``relax`` does the rest as before. With ``omegas`` (the frequencies the
        materials will be driven at) their four cases are solved together too
        (granwork.linear.drive_batch), which a ``drive`` of those frequencies then reads, bit for
        bit what it would solve alone."""
        self._driven.clear()  # the last batch's only
        if model.contact != "harmonic":
            return 0
        self._prefetched.clear()  # the points of the last batch only: a generation's worth of memory
        groups: dict = {}
        for m in materials:
            key = self._key(m, model)
            if key not in self._relaxed and _predicted_start(m):
                groups.setdefault((m.rows, m.cols), {}).setdefault(key, m)
        done = 0
        for todo in groups.values():
            mats = list(todo.values())[: self._cache_size]
            lat = mats[0].lattice
            ks = np.array([m.k for m in mats])
            starts = np.array([start.predicted(lat, m.k, contact_law(model)) for m in mats])
            relaxed = batch.relax_many(starts, ks, lat.diameter, lat.lx, lat.ly, model.mixing,
                                       relaxation_tolerance(model, lat.n))
            for key, (pos, point) in zip(todo, relaxed):
                if pos is not None and np.all(np.isfinite(pos)):
                    self._store(key, pos)
                    self._prefetched[key] = point
                    done += 1
        if omegas:
            self._drive_many(materials, model, omegas)
        return done

    def _drive_key(self, m: Material, model: Model, omegas) -> tuple:
        """What a drive's phasors and opening amplitudes depend on, besides the packing's point."""
        phase = m.phase if m.phase is not None else model.phase
        return (self._key(m, model), m.source_index, m.input1, m.input2, float(phase), tuple(omegas),
                float(model.mass), float(model.damping), float(model.amplitude))

    def _drive_many(self, materials, model: Model, omegas) -> None:
        """The drives of ``materials`` at ``omegas`` solved together into ``self._driven``, for
        those whose point ``drive`` will take is known now (relaxed by this prefetch or kept)."""
        ws = sorted({float(w) for w in omegas})
        todo: dict = {}
        for m in materials:
            key = self._key(m, model)
            if not _predicted_start(m) or key not in self._relaxed:
                continue
            point = self._prefetched.get(key) or self._points.get(key)
            if point is not None:
                todo.setdefault(self._drive_key(m, model, ws), (m, point))
        by_size: dict = {}
        for dkey, (m, point) in todo.items():
            by_size.setdefault(m.n, []).append((dkey, m, point))
        for group in by_size.values():
            if len(group) < 2:
                continue  # drive() alone does the same, without the stacking
            points = [point for _, _, point in group]
            u = drive_batch.steady_state_cases_many(
                [p.hessian() for p in points], model.mass, model.damping, ws,
                [(m.source_index, m.input1, m.input2) for _, m, _ in group], model.amplitude,
                [dkey[4] for dkey, _, _ in group])
            first, ok = drive_batch.opening_amplitude_many(u, model.amplitude, group[0][1].lattice.diameter, points)
            ratio = (model.amplitude / first.min(axis=-1)).tolist()  # [b, n_omega], as drive() divides
            for k, (dkey, _, point) in enumerate(group):
                if ok[k]:  # else drive() alone, as before (it raises where packing's minimum does)
                    self._driven[dkey] = (point, u[k], dict(zip(ws, ratio[k])))

    def _keep_point(self, key: tuple, point) -> None:
        self._point = (key, point)
        self._points[key] = point
        self._points.move_to_end(key)
        n = len(point.q) // 2
        limit = max(1, min(POINT_CACHE, POINT_CACHE_BYTES // (56 * n * n)))
        while len(self._points) > limit:
            self._points.popitem(last=False)

    def _store(self, key: tuple, pos: np.ndarray) -> None:
        self._relaxed[key] = pos
        if len(self._relaxed) > self._cache_size:
            self._relaxed.popitem(last=False)

    def relax(self, m: Material, model: Model) -> Packing:
        t0 = time.perf_counter()
        key = self._key(m, model)
        if key in self._relaxed:
            self._relaxed.move_to_end(key)
            pos = self._relaxed[key].copy()
            if key in self._prefetched:
                self._keep_point(key, self._prefetched.pop(key))
            elif key in self._points:
                self._keep_point(key, self._points[key])
        else:
            lat = m.lattice
            tol = relaxation_tolerance(model, m.n)
            args = (m.k, lat.diameter, lat.lx, lat.ly, model.mixing, contact_law(model))
            try:
                pos = point = None
                if _predicted_start(m):
                    # a start fixed by the genome (granwork.linear.start): closer than the lattice,
                    # and the same in every process; the lattice start stays the fallback
                    try:
                        pos, point = linear.relax_state(start.predicted(lat, m.k, contact_law(model)), *args,
                                                        method="newton", tol=tol)
                    except linear.RelaxationFailed:
                        pass
                if pos is None:
                    pos, point = linear.relax_state(lat.positions(), *args, tol=tol)
            except linear.RelaxationFailed as err:
                raise SimulationFailed(str(err)) from None
            if not np.all(np.isfinite(pos)):
                raise SimulationFailed("linear relaxation gave non-finite positions")
            if point is not None:
                self._keep_point(key, point)
            self._store(key, pos)
            pos = pos.copy()
        return Packing(relaxed=pos, native=pos, seconds=time.perf_counter() - t0)

    def drive(self, m: Material, model: Model, packing: Packing, scene: Scene, tracked: list[int]) -> Run:
        t0 = time.perf_counter()
        lat = m.lattice
        pos = packing.relaxed
        tracked = list(tracked)
        phase = m.phase if m.phase is not None else model.phase
        point = self._point_at(m, model, pos)
        omegas = scene_omegas(scene)
        a = model.amplitude
        done = self._driven.get(self._drive_key(m, model, omegas)) if self._driven and point is not None else None
        if done is not None and done[0] is point:  # solved by prefetch at this very point
            H, u, opening = point.hessian(), done[1], dict(done[2])
        else:
            if point is not None:  # the same Hessian and contacts, bit for bit, without recomputing
                H, terms = point.hessian(), point.opening_terms(lat.diameter)
            else:
                H = linear._hessian_auto(pos, m.k, lat.diameter, lat.lx, lat.ly, model.mixing, contact_law(model))
                terms = linear.opening_terms(lat.diameter, linear.contacts(pos, lat.diameter, lat.lx, lat.ly),
                                             linear._wall_contacts(pos, lat.diameter, lat.ly))
            u = linear.steady_state_cases(H, model.mass, model.damping, omegas, m.source_index, m.input1,
                                          m.input2, a, phase)  # [n_omega, 4, n, 2]
            # the drive amplitude over the one at which a contact first opens: the linear model's
            # validity, read off the responses already solved (the error estimate of a linear run)
            first = linear.opening_amplitude_of(u, a, terms)  # [n_omega, 4], every case at once
            opening = {w: float(a / first[j].min()) for j, w in enumerate(omegas)}
        at = {w: j for j, w in enumerate(omegas)}
        ut = u[:, :, tracked, 0]  # [n_omega, 4, k]: each trace's phasors are (disjoint) views of it
        transfer = None
        traces = []
        for item in scene:
            c = CASES.index(item[0])
            if type(item) is tuple:  # a plain (case, omega): one frequency
                phasors = {float(item[1]): ut[at[float(item[1])], c]}
            else:
                phasors = {w: ut[at[w], c] for w in drive_omegas(item)}
            noise = extras(item)[1]
            if not noise:
                traces.append(Trace(phasors=phasors))
                continue
            if transfer is None:
                transfer = _noise_transfer(H, model, m, tracked)
            traces.append(Trace(x=_noisy_series(pos, model, m, tracked, phasors, noise,
                                                 port_amplitudes(item[0], model.amplitude), *transfer)))
        return Run(packing, tuple(scene), tracked, traces, model, time.perf_counter() - t0,
                   meta={"opening_ratio": opening})


    def _point_at(self, m: Material, model: Model, pos: np.ndarray):
        """The dense kernel's point at ``pos`` [n, 2] for this material, or None where
        ``linear._hessian_auto`` would not build a dense all-pairs Hessian."""
        lat = m.lattice
        if not _dense_lattice(m.rows, m.cols):
            return None
        q = np.ascontiguousarray(pos, float).ravel()
        if self._point is not None:
            key, point = self._point
            if key == self._key(m, model) and point.q.tobytes() == q.tobytes():
                return point
        kernel = dense.Packing(m.k, lat.diameter, lat.lx, lat.ly, model.mixing, contact_law(model))
        point = kernel.at(q.copy())
        self._keep_point(self._key(m, model), point)
        return point


def _predicted_start(m: Material) -> bool:
    """Relax from ``granwork.linear.start.predicted``: where the small-packing kernel runs (its
    table costs one relaxation and 2n gradients per lattice, once per process)."""
    # every k > 0, as np.all(m.k > 0): a nan anywhere makes the sum nan (min alone may skip it)
    k = m.stiffness
    return _small_lattice(m.rows, m.cols) and min(k, default=1.0) > 0 and sum(k) == sum(k)


@functools.lru_cache(maxsize=64)
def _all_pairs_lattice(rows: int, cols: int, max_dof: int) -> bool:
    """Whether the small-packing kernel's all-pairs arrays take this lattice, with at most
    ``max_dof`` DOFs (asked a few times per evaluation)."""
    lat = Lattice(rows, cols)
    return lat.n <= linear._ALL_PAIRS_MAX_N and 2 * lat.n <= max_dof and lat.ly >= lat.diameter


def _dense_lattice(rows: int, cols: int) -> bool:
    """Where ``linear._hessian_auto`` builds a dense all-pairs Hessian (``_point_at``)."""
    return _all_pairs_lattice(rows, cols, linear._DENSE_MAX_DOF)


def _small_lattice(rows: int, cols: int) -> bool:
    """The lattice part of ``_predicted_start``."""
    return _all_pairs_lattice(rows, cols, linear._DENSE_NEWTON_MAX_DOF)


def _noise_transfer(H, model: Model, m: Material, tracked: list[int]):
    """Transfer functions ``[f, k, 3]`` from the x of (source, input1, input2) to the tracked x,
    on the rfft grid of a zero-padded record (linear, not circular, convolution from rest)."""
    dt, steps = model.timestep(m.lattice), model.steps
    nfft = 2 * steps
    freqs = 2 * np.pi * np.fft.rfftfreq(nfft, dt)
    ports = [m.source_index, m.input1, m.input2]
    rows = [2 * i for i in tracked]
    tf = np.array([linear.steady_state(H, model.mass, model.damping, w, ports, np.eye(3))[rows] for w in freqs])
    return tf, nfft


def _noisy_series(pos, model: Model, m: Material, tracked, phasors, noise, amplitudes, tf, nfft) -> np.ndarray:
    """x ``[k, steps]``: the steady state of the sine drive plus the response to the port noise."""
    dt, steps = model.timestep(m.lattice), model.steps
    t = dt * np.arange(steps)
    x = pos[tracked, 0][:, None] + sum(np.imag(z[:, None] * np.exp(1j * w * t)) for w, z in phasors.items())
    rows = np.zeros((3, steps))
    for j, p in enumerate((m.source_index, m.input1, m.input2)):
        if p in noise and amplitudes[j]:  # a held input stays held, as in LAMMPS
            rows[j] = noise[p]
    spec = np.fft.rfft(rows, nfft, axis=-1)  # [3, f]
    resp = np.fft.irfft(np.einsum("fkp,pf->kf", tf, spec), nfft, axis=-1)[:, :steps]
    return x + resp
