"""Adaptive fidelity and the error estimate of every run: spend time only where a material needs it.

``measure`` runs a scene once at the model's settings and estimates each omega's worst gain error
against the converged model (``granwork.measure.errors``) from what the run saw: the MD's
departure from the linear steady state it started on (the nonlinear transient), the drift between
the halves of the recorded window, the time-step error model. With ``model.adaptive`` a frequency
whose estimate is above ``model.tolerance`` is run again from the same relaxed packing with the
settle the transient needs (its size over the decay rate of the damped packing) and the time step
the nonlinear time-step error needs, up to ``MAX_PASSES`` runs; a material in the linear regime
is done after the first run, at the cost of the preset it starts from. Without ``model.adaptive``,
``model.rerun_above`` (the default preset's 1e-2) gives the same runs to the frequencies whose
first estimate is above it: results the estimate itself flags as wrong.

The physics says beforehand where a second run is likely (``opening_ratio``: the drive over the
amplitude at which the linear response opens a contact, ``linear.packing.opening_amplitude``);
the run's own numbers decide.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from granwork.linear import discrete, packing as linear
from granwork.measure import errors, gains as gains_mod
from granwork.system.drive import CASES, Scene, full_scene, scene_omegas
from granwork.system.material import Material
from granwork.system.model import Model, stability_limit
from granwork.system.state import Run, Trace

MAX_PASSES = 3
MAX_SETTLE = 40.0  # time units; beyond it the estimate is reported as it is (no silent cost blow-up)
MAX_DT_RATIO = 160.0  # finest time step a second run takes (D/160)
TARGET_SHARE = 0.4  # each of transient and time step aims at this share of the tolerance
# a run after a re-run (whose settle and step this module chose) is made only where it refines the
# step or its longer settle cuts the modelled transient to this fraction or less: held2 #2 at
# omega 20 was run a third time 0.03 time units longer than the second (21.88 against 21.86 at
# D/160, 0.29 s), which gave its estimate again (1.09e-3); held2 #3's third run, 2.7 time units
# longer (a cut to 0.39), took its error 2.4e-3 -> 5.0e-4. (A first re-run, from the preset's
# settle, is made whatever it changes: `adaptive`'s short ones still help, published #4 at omega
# 20 6.5e-4 -> 2.7e-4.)
MIN_TRANSIENT_CUT = 0.5


@dataclass
class Linear:
    """The linear analysis of a relaxed packing at the scene's frequencies (output only)."""
    discrete: dict  # omega -> [4] gains of the discrete linear model the MD run integrates
    linear_part: dict  # omega -> [4] |G_linear - G_linear,discrete| (the linear time-step error)
    opening_ratio: dict  # omega -> drive amplitude / amplitude at which a contact opens (worst case)
    rate: float  # slowest decay rate of the damped packing


def _free_dofs(m: Material) -> np.ndarray:
    ports = {m.source_index, m.input1, m.input2}
    return np.array([2 * i + d for i in range(m.n) if i not in ports for d in (0, 1)])


def analyse(m: Material, model: Model, positions: np.ndarray, omegas) -> Linear:
    """Linear responses, opening ratios and the decay rate on ``positions`` [n, 2]."""
    lat = m.lattice
    H = discrete.hessian(m, model, positions)
    ws = [float(w) for w in omegas]
    cont = discrete.responses(m, model, positions, ws, False)  # [w, 4, n, 2]
    scheme = model.damping_scheme if model.damping_scheme in discrete.SCHEMES else "half-step"
    disc = discrete.responses(m, replace(model, damping_scheme=scheme), positions, ws, True)
    a = model.amplitude
    denom = np.array([a * (1 + int(c[0]) + int(c[1])) for c in CASES])
    out = m.output_index
    g_c = {w: np.abs(cont[j][:, out, 0]) / denom for j, w in enumerate(ws)}
    g_d = {w: np.abs(disc[j][:, out, 0]) / denom for j, w in enumerate(ws)}
    ratio = {w: float(a / np.min(linear.opening_amplitude(positions, lat.diameter, lat.lx, lat.ly, cont[j], a)))
             for j, w in enumerate(ws)}
    rate = errors.decay_rate(H, model.mass, model.damping, _free_dofs(m))
    return Linear(g_d, {w: np.abs(g_c[w] - g_d[w]) for w in ws}, ratio, rate)


def _halves(m: Material, run: Run, omegas) -> dict:
    """The run's own gains ``{omega: ([4], [4])}`` over the first and second half of its window.

    At a frequency where a copy started on a period-2 orbit (``"orbit (period doubled)"``) each
    half is cut to an even number of periods, ending where the half ends: the response carries
    omega/2, which a fit over an odd number of periods of omega mixes into the gain of the half
    (held4 #3 at omega 20: halves of 3 periods each, an estimate 36x the error)."""
    model = run.model
    dt = model.timestep(m.lattice)
    start, stop = model.record_start(), model.steps
    mid = (start + stop) // 2
    doubled = _doubled_omegas(run)
    plain = [w for w in omegas if w not in doubled]
    out = {w: [] for w in omegas}

    def read(a: int, b: int, ws) -> None:
        part = Run(run.packing, run.scene, run.tracked,
                   [Trace(x=t.x[:, :b], discrete=False) for t in run.traces], replace(model, steps=b, discard=a / b))
        raw, _ = gains_mod.gain_parts(m, part, ws, partial=True)
        for w in ws:
            out[w].append(raw[w][:, 0])

    for a, b in ((start, mid), (mid, stop)):
        if plain:
            read(a, b, plain)
        for w in omegas:
            if w in doubled:
                read(b - _even_samples(b - a, 2 * math.pi / (w * dt)), b, [w])
    return out


def _doubled_omegas(run: Run) -> set[float]:
    """The frequencies at which a copy of ``run`` started on a period-2 orbit."""
    return {float(item[1]) for item, label in zip(run.scene, run.meta.get("orbit_start") or [])
            if label.startswith("orbit (") and "period doubled" in label}


def _even_samples(n: int, per: float) -> int:
    """The samples, at most ``n``, of the longest even number of periods of ``per`` samples (one
    sample over them, so the estimator's whole periods keep them all); ``n`` if under two."""
    even = 2 * int(n / per / 2)
    return min(n, int(math.ceil(even * per)) + 1) if even else n


def _windows(m: Material, run: Run, omegas) -> dict:
    """``{omega: ([3, 4] gains, lag)}``: the run's own gains over three consecutive windows of
    whole periods ending with the run (g[0] the latest), each as long as the whole periods of the
    recorded window or of a third of the run, whichever is shorter, and the lag between them in
    time units. The traces hold every step from 0, so the earlier windows reach into the settle.
    At a frequency with a period-2 start the windows hold an even number of periods (as
    :func:`_halves`). Raises ValueError where a window would hold no whole period."""
    model = run.model
    dt = model.timestep(m.lattice)
    start, stop = model.record_start(), model.steps
    doubled = _doubled_omegas(run)
    out = {}
    for w in omegas:
        period = 2 * math.pi / w
        periods = int(min(stop - start, stop // 3) * dt / period)
        if periods < 1:
            raise ValueError(f"the run is shorter than three periods at omega {w:g}")
        n = int(round(periods * period / dt))
        if w in doubled:
            n = _even_samples(min(stop - start, stop // 3), period / dt)
        rows = []
        for k in range(3):
            b = stop - k * n
            part = Run(run.packing, run.scene, run.tracked,
                       [Trace(x=t.x[:, :b], discrete=False) for t in run.traces],
                       replace(model, steps=b, discard=(b - n) / b))
            rows.append(gains_mod.gain_parts(m, part, [w], partial=True)[0][w][:, 0])
        out[w] = (np.array(rows), n * dt)
    return out


def case_terms(m: Material, run: Run, raw: dict, corr: dict | None, lin: Linear) -> dict:
    """{omega: the terms of the estimate case by case}: ``dev``, ``drift``, ``gap``,
    ``linear_part``, ``tail``, ``orbit_part`` [4] each (nan for a case the run did not drive: a
    re-run of some cases, ``gain_parts(partial=True)``) and the run's ``settle``, ``rate``,
    ``omega``, ``dt``, ``corrected``, ``scheme`` (``group_estimate`` sums them)."""
    model = run.model
    lat = m.lattice
    dt = model.timestep(lat)
    settle = model.record_start() * dt
    ws = list(raw)
    try:
        halves = _halves(m, run, ws)
    except ValueError:  # a half window too short for the estimator at the lowest omega
        halves = None
    try:
        wins = _windows(m, run, ws)
    except ValueError:
        wins = None
    orb = None
    if model.orbit_warm_start and corr is not None and run.meta.get("orbit_start"):
        from granwork.linear import orbit
        orb = orbit.correction(m, model, run.relaxed, ws, [m.output_index],  # the orbits are cached
                               items=gains_mod.driven_items(run.scene, ws))
    # the cases whose orbit start was refused as unstable (orbit.initial_states): they start on the
    # linear state and settle on a steady state nothing here computed, at a rate nothing computed
    # (held4 #3 at omega 20, case 11: a flip multiplier, -1.07; from the linear start the run is
    # 0.29 off after 4 time units, where the decay model's transient said 0.18)
    labels = run.meta.get("orbit_start") or []
    refused = {}
    for item, label in zip(run.scene, labels):
        if label == "linear (orbit unstable)":
            refused.setdefault(float(item[1]), []).append(CASES.index(item[0]))
    out = {}
    for w in ws:
        g = raw[w][:, 0] + (corr[w][:, 0] if corr else 0.0)
        sc = errors.scale(g)
        # the steady state the run started on: the discrete orbit where it started there
        ref = lin.discrete[w] if orb is None else np.where(orb[1][w], orb[2][w][:, 0], lin.discrete[w])
        # the correction of those: the nonlinear part's truncation (orbit.START_HARMONICS of the orbit)
        orbit_part = (np.zeros(len(g)) if orb is None else
                      np.where(orb[1][w], np.abs(corr[w][:, 0] - orb[3][w][:, 0]), 0.0) / sc)
        if model.warm_start:
            dev = np.abs(raw[w][:, 0] - ref) / sc
        else:  # from rest the whole response is transient at t = 0
            dev = np.abs(g) / sc
        # unknown drift (no two windows to compare) is taken as large as the transient itself
        drift = np.abs(halves[w][0] - halves[w][1]) / sc if halves else dev
        gap = np.zeros(len(g))
        if model.spectral == "fft":
            proj = gains_mod.gain_parts(m, replace(run, model=replace(model, spectral="projection")), [w],
                                        partial=True)[0]
            gap = np.abs(raw[w][:, 0] - proj[w][:, 0]) / sc
        linear_part = lin.linear_part[w] / sc
        tail = np.zeros(len(g))
        if wins and model.warm_start:
            dev_c = np.abs(raw[w][:, 0] - ref) / sc
            tail = errors.window_tail(wins[w][0], wins[w][1], lin.rate, g, dev_c, settle, lin.opening_ratio[w])
        if w in refused:  # their transient taken as undecayed (rate 0), at least as far as the
            # unstable orbit is from the linear state: the run may not have left the latter yet
            cs = refused[w]
            dev_u = np.fmax(np.abs(raw[w][cs, 0] - lin.discrete[w][cs]),  # fmax: a nan orbit gain is no bound
                            np.abs(_unstable_gains(m, run, w, cs) - lin.discrete[w][cs]))
            # (one number over the refused cases, as the whole frequency's transient was: each of them gets it)
            t_u = errors.transient(float(np.max(dev_u / sc[cs])), settle, 0.0)
            tail = np.array(tail, float)
            tail[cs] = np.fmax(tail[cs], t_u)
        out[w] = dict(dev=dev, drift=drift, gap=gap, linear_part=linear_part, tail=tail, orbit_part=orbit_part,
                      settle=settle, rate=lin.rate, omega=w, dt=dt, corrected=corr is not None,
                      scheme=model.damping_scheme)
    return out


def group_estimate(t: dict, cases: np.ndarray) -> float:
    """The estimate of the cases ``cases`` ([4] bool) of one omega's ``case_terms`` ``t``: each
    term's worst over those cases, summed (of all four: the frequency's estimate as it always was)."""
    def worst(a):
        return float(np.max(np.asarray(a)[cases]))
    return (errors.md_estimate(worst(t["dev"]), worst(t["drift"]), t["settle"], t["rate"], t["omega"], t["dt"],
                               corrected=t["corrected"], linear_part=worst(t["linear_part"]), scheme=t["scheme"],
                               spectral_gap=worst(t["gap"]), tail=worst(t["tail"]))
            + errors.ORBIT_CORRECTION_FACTOR * worst(t["orbit_part"]))


def _unstable_gains(m: Material, run: Run, omega: float, cases: list[int]) -> np.ndarray:
    """Output gains ``[len(cases)]`` of the discrete orbits the start refused as unstable (kept by
    the start: ``granwork.linear.orbit``), nan for one that did not converge."""
    from granwork.linear import harmonic, orbit
    model = run.model
    items = [(CASES[c], omega) for c in cases]
    orbs = orbit.items_orbits(m, model, run.relaxed, items, orbit.START_HARMONICS,
                              model.damping_scheme in discrete.SCHEMES)
    return np.array([harmonic.orbit_gains([o], m.output_index, o.free, model.amplitude, [CASES[c]])[0]
                     if o.converged else np.nan for o, c in zip(orbs, cases)])


def _next_model(m: Material, model: Model, lin: Linear, dev: float, estimate: float, omega: float) -> Model | None:
    """The settings of a second run for one omega, or None where nothing more can be bought."""
    tol = model.tolerance
    lat = m.lattice
    dt = model.timestep(lat)
    # settle: the transient TRANSIENT_FACTOR dev exp(-margin rate s) down to its share of tol
    need = errors.TRANSIENT_FACTOR * dev / (TARGET_SHARE * tol)
    settle = math.log(max(need, 1.0)) / (errors.DECAY_MARGIN * lin.rate)
    settle = min(max(settle, model.record_start() * dt), MAX_SETTLE)
    # time step: the nonlinear dt error (omega dt)^2 dev DT_FACTOR down to its share
    e_dt = errors.timestep(dev, omega, dt, True, 0.0, model.damping_scheme)
    ratio = lat.diameter / dt
    while e_dt > TARGET_SHARE * tol and ratio < MAX_DT_RATIO:
        ratio *= 2
        e_dt /= 4
    ratio = min(ratio, MAX_DT_RATIO)
    record = model.steps * dt - model.record_start() * dt
    new = replace(model, dt=None, dt_ratio=float(ratio), steps=None, discard=None, settle=float(settle),
                  record=float(record))
    if (abs(settle - model.record_start() * dt) < 1e-9 and ratio == lat.diameter / dt):
        return None
    return new


def _worth_again(m: Material, current: Model, nxt: Model, lin: Linear) -> bool:
    """Whether a run at ``nxt`` after a re-run at ``current`` (both chosen by
    :func:`_next_model`) can buy more than the one before: a finer step, or a settle long enough
    longer to cut the modelled transient to ``MIN_TRANSIENT_CUT``."""
    lat = m.lattice
    if nxt.timestep(lat) < current.timestep(lat) * (1 - 1e-9):
        return True
    longer = nxt.resolve(lat).record_start() * nxt.timestep(lat) - current.record_start() * current.timestep(lat)
    return math.exp(-errors.DECAY_MARGIN * lin.rate * longer) <= MIN_TRANSIENT_CUT


def run_scene(engine, m: Material, model: Model, scene: Scene, tracked: list[int] | None = None,
              packing=None) -> Run:
    """Relax (unless ``packing`` is given) and drive ``scene``; the recorded window is lengthened
    to the model's ``min_periods`` of the lowest driven frequency. Raises SimulationFailed."""
    tracked = [m.output_index] if tracked is None else list(tracked)
    model = model.for_omegas(m.lattice, scene_omegas(scene))
    packing = packing if packing is not None else engine.relax(m, model)
    return engine.drive(m, model, packing, scene, tracked)


def rerun_cases(t: dict, tolerance: float) -> np.ndarray:
    """[4] bool: the cases of one omega's ``case_terms`` ``t`` to run again, those whose own
    estimate exceeds ``tolerance``; all four where the others together (``group_estimate``) would
    still exceed it, or where no case alone does (the frequency's estimate sums the worst of each
    term over different cases)."""
    n = len(CASES)
    own = np.array([group_estimate(t, np.arange(n) == c) for c in range(n)])
    sel = own > tolerance
    if not sel.any() or (not sel.all() and group_estimate(t, ~sel) > tolerance):
        return np.ones(n, bool)
    return sel


def measure(engine, m: Material, model: Model, scene, tracked=None, packing=None):
    """(run, raw gains, correction or None, {omega: estimate}, passes, reruns): ``scene`` driven from one
    relaxation, the estimate of every omega, and (``model.adaptive``) the frequencies whose estimate
    exceeds ``model.tolerance`` driven again with a longer settle and a finer step where that helps;
    without adaptive, only those whose first estimate exceeds ``model.rerun_above`` are.
    Of a scene of plain (case, omega) copies only the cases ``rerun_cases`` picks are driven again
    (one copy at D/160 costs 0.3-0.45 of four); the gains and corrections of a re-run case replace
    the first run's, and the frequency's estimate is the larger of its re-run cases' and its kept
    cases' (each ``group_estimate`` of its own run). ``reruns`` maps each re-run frequency to
    (the model its re-run cases' gains now come from, in time units as chosen; those cases [4] bool)."""
    run = run_scene(engine, m, model, scene, tracked, packing)
    raw, corr = gains_mod.gain_parts(m, run)
    discrete_run = any(t.x is not None and t.discrete for t in run.traces)
    if not discrete_run and "error_estimate" in run.meta:  # the engine's own (harmonic balance)
        return run, raw, corr, dict(run.meta["error_estimate"]), 1, {}
    if not discrete_run:
        ratio = run.meta.get("opening_ratio") or analyse(m, model, run.relaxed, list(raw)).opening_ratio
        return run, raw, corr, {w: errors.linear_estimate(ratio[w]) for w in raw}, 1, {}
    lin = analyse(m, run.model, run.relaxed, list(raw))
    first = case_terms(m, run, raw, corr, lin)  # the terms of the first run, which the kept cases keep
    every = np.ones(len(CASES), bool)
    est = {w: group_estimate(t, every) for w, t in first.items()}
    passes, reruns = 1, {}
    chosen: dict = {}  # omega -> [4] bool: the cases re-run (the same ones on every later pass)
    simultaneous = len(scene) != len(CASES) * len(scene_omegas(scene))
    current = run.model
    # without adaptive, only the frequencies flagged above rerun_above get its runs (to tolerance)
    flagged = set(est) if model.adaptive else {w for w in est if model.rerun_above is not None
                                                and est[w] > model.rerun_above}
    while flagged and passes < MAX_PASSES and max(est[w] for w in flagged) > model.tolerance:
        todo = [w for w in est if w in flagged and est[w] > model.tolerance]
        for w in todo:
            if w not in chosen:
                chosen[w] = every if simultaneous else rerun_cases(first[w], model.tolerance)
        # the departure from the linear state sizes the run: of all four cases before a first re-run
        # (as when all four were re-run), after it of the re-run cases (their gains come from it)
        devs = {w: errors.relative(raw[w][on, 0], lin.discrete[w][on], raw[w][on, 0])
                for w in todo for on in [chosen[w] if w in reruns else every]}
        worst = max(todo, key=lambda w: est[w])
        nxt = _next_model(m, current, lin, devs[worst], est[worst], max(todo))
        if nxt is None or (passes > 1 and not _worth_again(m, current, nxt, lin)):
            break
        lat = m.lattice
        if nxt.timestep(lat) >= stability_limit(lat, nxt.mixing, nxt.contact, nxt.mass, nxt.damping,
                                                nxt.damping_scheme):
            break
        sub = scene if simultaneous else tuple(item for item in full_scene(todo)
                                                  if chosen[item[1]][CASES.index(item[0])])
        rerun = run_scene(engine, m, nxt, sub, tracked, run.packing)
        r2, c2 = gains_mod.gain_parts(m, rerun, partial=True)
        lin2 = analyse(m, rerun.model, rerun.relaxed, list(r2))
        t2 = case_terms(m, rerun, r2, c2, lin2)
        passes += 1
        current = rerun.model
        for w in r2:
            sel = chosen.get(w, every)
            est[w] = group_estimate(t2[w], sel)
            if not sel.all():
                est[w] = max(est[w], group_estimate(first[w], ~sel))
            raw[w] = np.where(sel[:, None], r2[w], raw[w])
            if corr is not None and c2 is not None:
                corr[w] = np.where(sel[:, None], c2[w], corr[w])
            lin.discrete[w] = np.where(sel, lin2.discrete[w], lin.discrete[w])
            reruns[w] = (nxt, sel)
    return run, raw, corr, est, passes, reruns
