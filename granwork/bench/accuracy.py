"""Run time against error: the accuracy study behind the fidelity presets (``granwork bench accuracy``).

Truth is the converged model: the second-order scheme at dt = D/640, 40 time units from rest with
the first 28 discarded (the transient has decayed by exp(-14)), amplitude by exact projection on
whole periods; checked against itself (``checked_truth``: the transient its own earlier windows
say is left), run longer where that exceeds 1e-4 and flagged where 160 time units do not settle it.
Every other configuration -- damping scheme, time step, cold or warm start, run
length and settle time, spectral estimator -- is scored by its worst gain error against truth,
e = |G - G_truth| / max(G_truth, 0.1) over materials, omegas and cases (so e <= 1e-3 means 0.1%
of truth, or 1e-4 absolute for gains under 0.1). The worst error is reported over all materials
and over those in the linear regime (linear engine within 1% of truth): where contacts open and
close during a period the force has a kink at contact and every scheme converges slowly, so those
materials are listed apart, with the truth's own uncertainty (D/320 against D/640).
Runs of different lengths are prefixes of one
long run per (scheme, dt, start), so the study measures each trajectory once; the time of a
configuration is the relaxation plus its steps at the per-step cost measured on that long run.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from granwork.linear import discrete
from granwork.measure import gains as gains_mod
from granwork.evaluation import engine_gains, run_scene
from granwork.md.engine import LammpsEngine
from granwork.system.drive import full_scene
from granwork.system.state import Run, Trace
from granwork.system.material import Material
from granwork.system.model import Model, model_for

TRUTH_DT_RATIO = 640.0
TRUTH_TIME, TRUTH_SETTLE = 40.0, 28.0
# (run length, settle) in time units; the first is the published 10,000 samples at D/40, half kept
WINDOWS = ((26.38, 13.19), (20.0, 16.0), (12.0, 9.0), (8.0, 6.0), (6.0, 4.0), (4.5, 3.0))
SCHEMES = ("published", "half-step", "second-order")
DT_RATIOS = (40.0, 60.0, 80.0, 160.0)
LINEAR_REGIME = 1e-2  # a material whose linear gains are within 1% of truth: no contact opens


def truth_model() -> Model:
    return model_for("published", damping_scheme="second-order", dt_ratio=TRUTH_DT_RATIO, spectral="projection")


def _samples(m: Material, dt_ratio: float, t: float) -> int:
    return int(round(t / (m.lattice.diameter / dt_ratio))) + 1


def truth(m: Material, omegas: list[float], engine: LammpsEngine) -> dict[float, np.ndarray]:
    n = _samples(m, TRUTH_DT_RATIO, TRUTH_TIME)
    model = replace(truth_model(), steps=n, discard=(_samples(m, TRUTH_DT_RATIO, TRUTH_SETTLE) - 1) / n)
    g, _ = engine_gains(engine, m, model, omegas)
    return {w: v[:, 0] for w, v in g.items()}


TRUTH_UNCERTAINTY = 1e-4  # a truth whose own windows leave more than this is run longer
TRUTH_MAX_TIME = 160.0  # time units; a truth still unsettled there is flagged, not extended further
TRUTH_Q_MAX = 0.95  # per window lag: a change that does not shrink is taken to shrink this slowly


def window_uncertainty(g: np.ndarray) -> float:
    """The transient left in the latest of three equal windows from their gains ``g`` [3, 4]
    (g[0] the latest), in the benchmark's measure: |d1| q / (1 - q), d1 = g[0] - g[1], q the
    measured shrink |d1| / |d0| of the change (d0 = g[1] - g[2]), TRUTH_Q_MAX where it does not
    shrink. Worst over the cases."""
    g = np.asarray(g, float)
    sc = np.maximum(g[0], 0.1)
    d1, d0 = np.abs(g[0] - g[1]) / sc, np.abs(g[1] - g[2]) / sc
    q = np.where(d1 < d0, d1 / np.maximum(d0, 1e-300), TRUTH_Q_MAX)
    q = np.minimum(q, TRUTH_Q_MAX)
    return float(np.max(d1 * q / (1 - q)))


def _windows(m: Material, run: Run, omega: float, length: float) -> np.ndarray:
    """Gains [3, 4] of ``run`` at ``omega`` over three consecutive windows of whole periods, each
    as close to ``length`` time units as whole periods allow, the latest ending with the run (the
    traces hold every step from 0)."""
    dt = run.model.timestep(m.lattice)
    period = 2 * np.pi / omega
    n = int(round(int(length / period) * period / dt))
    stop = run.model.steps
    rows = []
    for k in range(3):
        b = stop - k * n
        part = Run(run.packing, run.scene, run.tracked, [Trace(x=t.x[:, :b], discrete=True) for t in run.traces],
                   replace(run.model, steps=b, discard=(b - n) / b, linear_correction=False))
        rows.append(gains_mod.gains(m, part, [omega])[omega][:, 0])
    return np.array(rows)


def checked_truth(m: Material, omegas: list[float], engine: LammpsEngine, tolerance: float = TRUTH_UNCERTAINTY,
                  max_time: float = TRUTH_MAX_TIME) -> tuple[dict[float, np.ndarray], dict[float, dict]]:
    """(truth gains ``{omega: [4]}``, ``{omega: {"uncertainty", "time", "settled"}}``): ``truth``,
    checked against itself. The run from rest is read over three windows of TRUTH_TIME -
    TRUTH_SETTLE time units (the truth's own window and the two before it); where the transient
    they leave (``window_uncertainty``) exceeds ``tolerance`` that omega is run again twice as
    long (the same window at its end), up to ``max_time``; still over it there, it is reported
    with ``settled`` False. Contacts that open can decay at a tenth of the linearised rate
    (held-out material seed 1012 #18 at omega 20: the 28..40 truth is 3.4% off), and the
    benchmark must not score against such a truth silently."""
    record = TRUTH_TIME - TRUTH_SETTLE
    out, check = {}, {}
    todo, t_run = [float(w) for w in omegas], TRUTH_TIME
    while todo:
        n = _samples(m, TRUTH_DT_RATIO, t_run)
        model = replace(truth_model(), steps=n, discard=(_samples(m, TRUTH_DT_RATIO, t_run - record) - 1) / n)
        run = run_scene(engine, m, model, full_scene(todo))
        g = gains_mod.gains(m, run, todo)
        again = []
        for w in todo:
            u = window_uncertainty(_windows(m, run, w, record))
            out[w] = g[w][:, 0]
            check[w] = {"uncertainty": u, "time": t_run, "settled": u <= tolerance}
            if u > tolerance and 2 * t_run <= max_time:
                again.append(w)
        todo, t_run = again, 2 * t_run
    return out, check


@dataclass
class Config:
    scheme: str
    dt_ratio: float
    warm: bool
    run_time: float
    settle: float
    spectral: str
    correction: bool = False

    def label(self) -> str:
        return (f"{self.scheme:12s} D/{self.dt_ratio:<4g} {'warm' if self.warm else 'rest':4s} "
                f"T={self.run_time:<5g} settle={self.settle:<5g} {self.spectral}")

    def model(self, m: Material) -> Model:
        n = _samples(m, self.dt_ratio, self.run_time)
        start = _samples(m, self.dt_ratio, self.settle) - 1
        return model_for("published", damping_scheme=self.scheme, dt_ratio=self.dt_ratio, spectral=self.spectral,
                         warm_start=self.warm, steps=n, discard=start / n, linear_correction=self.correction)


def error(g: np.ndarray, t: np.ndarray) -> float:
    return float(np.max(np.abs(g - t) / np.maximum(t, 0.1)))


def study(materials: list[Material], omegas: list[float], schemes=SCHEMES, dt_ratios=DT_RATIOS,
          windows=WINDOWS, progress=None) -> tuple[list[dict], list[dict], list[dict]]:
    """(configuration rows sorted by time, per-material rows, truth gains per material).

    Configuration rows: worst error over all materials and over the linear-regime ones, the
    estimated time per material (one omega's four cases), and whether it is on the Pareto front
    of (time, linear-regime error).
    """
    from granwork.linear.engine import LinearEngine
    engine, lin = LammpsEngine(), LinearEngine()
    truths, info = [], []
    for i, m in enumerate(materials):
        tr, chk = checked_truth(m, omegas, engine)
        truths.append(tr)
        gl, _ = engine_gains(lin, m, model_for("published"), omegas)
        lin_err = max(error(gl[w][:, 0], tr[w]) for w in omegas)
        info.append({"material": i, "linear_vs_truth": lin_err, "linear_regime": lin_err < LINEAR_REGIME,
                     "truth_uncertainty": max(c["uncertainty"] for c in chk.values()),
                     "truth_time": max(c["time"] for c in chk.values()),
                     "truth_settled": all(c["settled"] for c in chk.values())})
        if progress:
            progress(f"truth {i + 1}/{len(materials)} (linear engine off by {lin_err:.1e}; own uncertainty "
                     f"{info[-1]['truth_uncertainty']:.1e} after {info[-1]['truth_time']:g} time units)")
    errors: dict[tuple, list[float]] = {}
    seconds: dict[tuple, list[float]] = {}
    longest = max(t for t, _ in windows)
    for scheme in schemes:
        for r in dt_ratios:
            for warm in (False, True):
                for m, tr in zip(materials, truths):
                    n_all = _samples(m, r, longest)
                    base = model_for("published", damping_scheme=scheme, dt_ratio=r, warm_start=warm, steps=n_all)
                    run = run_scene(engine, m, base, full_scene(omegas))
                    per_step = run.seconds / (n_all * len(omegas))  # one omega's four cases
                    # the correction depends on the scheme and dt only, not on the window
                    t0 = time.perf_counter()
                    corr = (discrete.correction(m, base, run.relaxed, omegas, [m.output_index])
                            if scheme in discrete.SCHEMES else None)
                    corr_seconds = (time.perf_counter() - t0) / len(omegas)
                    for t_run, settle in windows:
                        for spectral in ("fft", "projection"):
                            for fix in ((False, True) if corr is not None else (False,)):
                                model = Config(scheme, r, warm, t_run, settle, spectral, fix).model(m)
                                key = (scheme, r, warm, t_run, settle, spectral, fix)
                                # the run's first samples, read as a run of this length; the
                                # correction, computed once above, is added here
                                short = Run(run.packing, run.scene, run.tracked,
                                            [Trace(x=t.x[:, :model.steps], discrete=True) for t in run.traces],
                                            replace(model, linear_correction=False))
                                e = 0.0
                                for w in omegas:
                                    g = gains_mod.gains(m, short, [w])[w][:, 0]
                                    if fix:
                                        g = g + corr[w][:, 0]
                                    e = max(e, error(g, tr[w]))
                                errors.setdefault(key, []).append(e)
                                seconds.setdefault(key, []).append(
                                    run.packing.seconds + per_step * model.steps + (corr_seconds if fix else 0.0))
                if progress:
                    progress(f"{scheme} D/{r:g} {'warm' if warm else 'rest'} done")
    linear_ok = np.array([x["linear_regime"] for x in info])
    rows = []
    for key, es in errors.items():
        scheme, r, warm, t_run, settle, spectral, fix = key
        es = np.array(es)
        rows.append({"scheme": scheme, "dt_ratio": r, "warm_start": warm, "run_time": t_run, "settle": settle,
                     "spectral": spectral, "linear_correction": fix, "worst_error": float(es.max()),
                     "worst_error_linear_regime": float(es[linear_ok].max()) if linear_ok.any() else None,
                     "seconds": float(np.median(seconds[key]))})
    rows.sort(key=lambda row: row["seconds"])
    best = np.inf
    for row in rows:
        e = row["worst_error_linear_regime"] if row["worst_error_linear_regime"] is not None else row["worst_error"]
        row["pareto"] = e < best
        best = min(best, e)
    return rows, info, truths


def format_rows(rows: list[dict], only_front: bool = False) -> str:
    head = (f"{'scheme':12s} {'dt':>6s} {'start':5s} {'T':>6s} {'settle':>6s} {'spectral':10s} {'corr':4s} {'ms/material':>11s} "
            f"{'worst (linear regime)':>21s} {'worst (all)':>11s}  front")
    lines = [head, "-" * len(head)]
    for r in rows:
        if only_front and not r["pareto"]:
            continue
        lin = "n/a" if r["worst_error_linear_regime"] is None else f"{r['worst_error_linear_regime']:.2e}"
        lines.append(f"{r['scheme']:12s} D/{r['dt_ratio']:<4g} {'warm' if r['warm_start'] else 'rest':5s} "
                     f"{r['run_time']:6g} {r['settle']:6g} {r['spectral']:10s} {'yes' if r['linear_correction'] else 'no':4s} "
                     f"{1e3 * r['seconds']:11.1f} "
                     f"{lin:>21s} {r['worst_error']:11.2e}  {'*' if r['pareto'] else ''}")
    return "\n".join(lines)


def presets(materials: list[Material], omegas: list[float], truths: list[dict], info: list[dict],
            names=("published", "accurate", "adaptive", "linear")) -> list[dict]:
    """Each fidelity preset (and the linear engine) run as users run it: the measured median time
    per material and omega, and the worst error over the linear-regime and over all materials; and
    how often each result's own ``error_estimate`` bounds its true error and is within 10x of it
    (or below 1e-3)."""
    from granwork.evaluation import evaluate
    from granwork.linear.engine import LinearEngine
    engines = {"lammps": LammpsEngine(), "linear": LinearEngine()}
    linear_ok = [x["linear_regime"] for x in info]
    rows = []
    for name in names:
        model = model_for("published" if name == "linear" else name)
        engine = engines["linear" if name == "linear" else "lammps"]
        engine_gains(engine, materials[0], model, omegas[:1])  # warm-up, not timed
        errs, times, bound, tight = [], [], [], []
        for m, tr in zip(materials, truths):
            e = 0.0
            for w in omegas:
                t0 = time.perf_counter()
                ev = evaluate(m, model, [w], engine)
                times.append(time.perf_counter() - t0)
                ew = error(ev.gains[w], tr[w]) if ev.ok else np.inf
                est = ev.error_estimate[w] if ev.ok else np.nan
                bound.append(est >= ew)
                tight.append(est <= max(10 * ew, 1e-3))
                e = max(e, ew)
            errs.append(e)
        errs = np.array(errs)
        ok = np.array(linear_ok)
        rows.append({"preset": name, "median_s": float(np.median(times)),
                     "worst_error_linear_regime": float(errs[ok].max()) if ok.any() else None,
                     "worst_error": float(errs.max()), "estimate_bounds": float(np.mean(bound)),
                     "estimate_within_10x": float(np.mean(tight))})
    return rows


def format_presets(rows: list[dict]) -> str:
    head = (f"{'fidelity':10s} {'ms/material/omega':>18s} {'worst (linear regime)':>22s} {'worst (all)':>12s} "
            f"{'estimate bounds':>15s} {'within 10x':>10s}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lin = "n/a" if r["worst_error_linear_regime"] is None else f"{r['worst_error_linear_regime']:.2e}"
        lines.append(f"{r['preset']:10s} {1e3 * r['median_s']:18.1f} {lin:>22s} {r['worst_error']:12.2e} "
                     f"{r['estimate_bounds']:15.0%} {r['estimate_within_10x']:10.0%}")
    return "\n".join(lines)
