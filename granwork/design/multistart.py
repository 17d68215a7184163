"""Polish that escapes minimax corners: many starts, an MD-corrected refinement, a robust objective.

A polish from one start (granwork.design.polish) follows the gradient to the nearest corner of the
minimax, where several gain errors are equal and no direction lowers all of them (the published
single-NAND bests stop at four errors of 0.125). The gains are cheap to differentiate (one linear
solve and its adjoint, ~6 ms on 5 x 6), so a global search of local descents costs little:

1. starts: linear descents (:func:`descend`, sequential linear programming in a trust region, the
   whole box [1, 10]) from the material itself (equal neighbours split, as in polish.py) and from
   ``starts - 1`` uniform random stiffness sets; the ports, omega and phase are the material's;
2. perturbed restarts (monotonic basin hopping): from the best point so far, every stiffness
   moved by N(0, s) (:func:`hop`), descended again with that point's MD offset (``abandon``: a
   restart still above ABANDON[1] times the best V after ABANDON[0] iterations is given up;
   ``stall = N``: the chain of hops restarts from a fresh random point after N hops without an
   MD-confirmed gain of STALL_GAIN, the search's best kept across those restarts;
   ``least_squares = E``: every descent first takes E bounded least-squares evaluations,
   :func:`least_squares_stage`, so that a restarted chain of hops reaches its corner in a few
   descents; both measured options, not the default: docs/history/gradient_design.md); steps 1-2
   run as ``chains`` independent searches at once (:func:`polish_multistart`), the best of them
   going on to step 4;
3. MD decides: a descent whose linear value beats the best is scored by MD (the caller's engine),
   and kept only if its MD-corrected value V (the offset measured there) is lower. So the search
   never keeps a design the linear model alone likes (measured: linear 0.054 / MD 0.25 and linear
   0.063 / MD 0.76 among polycomputation designs kept without this check);
4. the best point is refined in MD-checked trust-region rounds (offset refreshed at each accepted
   point, as polish.py), the original material staying a candidate; ``grid``: polish.grid_search
   from the result and from the search's two previous improvements, the best grid material MD saw kept.

Objective. With perturbation samples delta_s (``[S, n]``; the nominal objective is S = 1, delta = 0)
and the offset D, the value of k is

    V(k) = mean_s max_jc |t_jc - G_jc(clip(k + delta_s, 1, 10)) - D_jc|,

minimised in epigraph form (variables k and one t_s per sample, constraints |r_sc| <= t_s), with the
exact Jacobian of every sample (zero for a coordinate the clip holds). ``robust=sigma`` draws S
samples of N(0, sigma) once, from ``seed``: a sample-average approximation of the expected
unrounded worst error under fabrication error, its samples fixed so the problem stays smooth. The
offset is the nominal point's MD offset applied to every sample (MD is not run on the samples).
Ranking of the candidates: nominal, the MD published F then the MD unrounded worst error; robust,
the MD-corrected V first.
"""
from __future__ import annotations

import math
import multiprocessing
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linprog

from granwork.design.polish import (PolishResult, _Problem, _split_equal_neighbours, grid_search)
from granwork.system.material import K_MAX, K_MIN, Material
from granwork.system.model import Model

TRUST0 = 1.0  # the refinement's first trust box half-width (as polish.TRUST0)
TRUST_MIN = 1e-3
LINEAR_SHARE = 0.6  # share of max_seconds the linear search may use before refinement starts
# seconds a chain of another process is waited for after the search's share of the time bound:
# its last descent and MD check (a descent took 0.2-3 s on 5 x 6 at the default settings)
CHAIN_GRACE = 30.0
HOP_SIGMA = 1.0  # scale of the perturbed restarts (polycomputation from published single-NAND
# bests, linear search: 0.039 after 300 hops at 0.5, 0.063 at 1.0, 0.023 at 2.0; no scale best on all)
STOP = 0.004  # a linear worst error below this rounds to F = 0.00 with room for the MD offset
STALL_GAIN = 0.002  # with ``stall``: a chain's MD-confirmed gain smaller than this does not count as progress
UNTIE = 1e-6  # ``untie``: disk i's box is [1 + i UNTIE, 10 - i UNTIE] (distinct bounds, see untied_bounds)
HOP_KINDS = ("perturb", "redraw", "split")  # ``hop_kind``: every second hop is redraw_hop / split_hop
REDRAW = (2, 8)  # redraw_hop redraws between 2 and 8 stiffnesses
ABANDON = (8, 2.0)  # a restart still above 2x the best V after 8 SLP iterations is given up (one
# recorded polycomputation search, 204 descents: 37 % of the iterations, no MD-confirmed improvement lost)


@dataclass
class MultistartResult(PolishResult):
    improvements: list[dict] = field(default_factory=list)  # the search's MD-confirmed improvements
    trace: list[dict] = field(default_factory=list)  # one row per descent: candidate V, MD V, best so far
    robust: dict | None = None  # {"sigma", "samples", "before", "after"}: V before and after
    chains: list[dict] = field(default_factory=list)  # one row per independent chain (``chains``): its best


def perturbation_samples(n: int, sigma: float, count: int, rng: np.random.Generator) -> np.ndarray:
    """``[count, n]`` stiffness perturbations N(0, sigma) (a fabrication error of every disk)."""
    return rng.normal(0.0, sigma, size=(count, n))


def untied_bounds(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-disk stiffness bounds ``(lo [n], hi [n])``, disk i's ``[1 + i UNTIE, 10 - i UNTIE]``: all 2n
    values distinct, so no two disks a descent pushes to a bound (or a clip holds there) become
    exactly equal. Why: under the published mixing law two equal touching disks make a contact of
    k, two that differ by 1e-9 one of about k/2; a search whose disks share the bounds [1, 10]
    ends with groups of equal disks at 10, where any step that moves one disk of a group jumps
    the gains and the trust region collapses (docs/history/gradient_design.md). With these bounds the search sees
    the series law everywhere (smooth)."""
    i = np.arange(n)
    return K_MIN + i * UNTIE, K_MAX - i * UNTIE


def sample_errors(p: _Problem, k: np.ndarray, deltas: np.ndarray, offset: np.ndarray, jacobian: bool = True):
    """Residuals ``r [S, k_obj * 4] = t - G(clip(k + delta_s)) - D`` and (``jacobian``) dr/dk ``[S, k_obj * 4, n]``;
    the clip is to ``p.k_bounds`` (the box [1, 10], or untied_bounds)."""
    n = len(k)
    k_lo, k_hi = p.k_bounds
    t = p.targets.ravel()
    res = np.empty((len(deltas), t.size))
    jac = np.empty((len(deltas), t.size, n)) if jacobian else None
    for s, d in enumerate(deltas):
        ks = np.clip(k + d, k_lo, k_hi)
        g, dg = p.linear_gains(ks, jacobian)
        res[s] = t - g.ravel() - offset.ravel()
        if jacobian:
            inside = (k + d > k_lo) & (k + d < k_hi)  # a clipped coordinate does not move G
            jac[s] = -dg.reshape(t.size, n) * inside
    return res, jac


def value(p: _Problem, k: np.ndarray, deltas: np.ndarray, offset: np.ndarray) -> float:
    """V(k): the mean over samples of the worst absolute error (module docstring)."""
    r, _ = sample_errors(p, k, deltas, offset, False)
    return float(np.abs(r).max(axis=1).mean())


def descend(p: _Problem, k0: np.ndarray, deltas: np.ndarray, offset: np.ndarray, lo, hi, steps: int,
            trace: list | None = None, trust: float = TRUST0, penalty=None, abandon: tuple | None = None):
    """Minimise V in the box [lo, hi] from ``k0`` by sequential linear programming in a trust region;
    returns (k, V(k)). ``trace`` gets V after each iteration (accepted or not: V of the current point).

    ``abandon = (j, limit)``: stop after iteration ``j`` when the value is still above ``limit`` (a
    restart that far above the best point after a few steps seldom ends below it, see ABANDON).

    ``penalty`` (k -> float >= 0, e.g. :func:`opening_penalty`): steps are accepted on V + penalty
    instead of V (a merit function; the LP still models V alone, so a step the penalty rejects
    shrinks the trust region as a bad prediction does), and the value returned includes it.

    Each iteration linearises every residual, r_s(k + d) ~ r_s + J_s d, and solves the LP
    min mean_s t_s s.t. -t_s <= r_s + J_s d <= t_s, |d| <= trust (HiGHS): the minimax's corners are
    an LP's vertices, where SLSQP's quadratic model on the whole box wanders (measured: V up and
    down by 0.3 over 400 iterations, 6 random polycomputation starts). The step is taken when V
    falls; the trust radius doubles when the prediction holds (ratio > 0.75 at the radius), is
    quartered when V rises, halved when the ratio is below 0.25; it stops below TRUST_MIN or when
    the LP predicts no decrease.
    """
    n, s_count = len(k0), len(deltas)
    k = np.clip(np.asarray(k0, float), lo, hi)
    r, J = sample_errors(p, k, deltas, offset)
    v = float(np.abs(r).max(axis=1).mean())
    pen = penalty(k) if penalty is not None else 0.0
    m = r.shape[1]
    c = np.concatenate([np.zeros(n), np.full(s_count, 1.0 / s_count)])
    tblock = -np.kron(np.eye(s_count), np.ones((m, 1)))  # -t_s on the rows of sample s
    for it in range(steps):
        if trust < TRUST_MIN:
            break
        j2 = J.reshape(s_count * m, n)
        a_ub = np.block([[j2, tblock], [-j2, tblock]])
        b_ub = np.concatenate([-r.ravel(), r.ravel()])
        bounds = [(max(lo[i] - k[i], -trust), min(hi[i] - k[i], trust)) for i in range(n)] + [(0, None)] * s_count
        lp = linprog(c, A_ub=a_ub, b_ub=b_ub, bounds=bounds, method="highs")
        if lp.status != 0:
            break
        pred = v - lp.fun
        if pred <= 1e-12:  # stationary for the linearised minimax at this radius
            break
        d = lp.x[:n]
        k_new = np.clip(k + d, lo, hi)
        r_new, J_new = sample_errors(p, k_new, deltas, offset)
        v_new = float(np.abs(r_new).max(axis=1).mean())
        pen_new = penalty(k_new) if penalty is not None else 0.0
        ratio = (v + pen - v_new - pen_new) / pred
        if ratio > 0.75 and np.abs(d).max() > 0.99 * trust:
            trust *= 2.0
        elif ratio <= 0:
            trust /= 4.0
        elif ratio < 0.25:
            trust /= 2.0
        if v_new + pen_new < v + pen:
            k, r, J, v, pen = k_new, r_new, J_new, v_new, pen_new
        if trace is not None:
            trace.append(v + pen)
        if abandon is not None and it + 1 >= abandon[0] and v + pen > abandon[1]:
            break
    return k, v + pen


def least_squares_stage(p: _Problem, k0: np.ndarray, deltas: np.ndarray, offset: np.ndarray, lo, hi,
                        evaluations: int) -> np.ndarray:
    """``k0`` moved by at most ``evaluations`` bounded Gauss-Newton (scipy ``least_squares``, trf)
    evaluations on the sum of squares of every residual (all samples stacked), the start of a
    :func:`descend`. Why: from a random start the SLP's LP stops at the first corner of the
    minimax where no linearised step lowers the worst error (polycomputation, ports (29, 2), 8
    random starts: 0.26-0.82), while the smooth sum of squares is followed past those corners
    (the same starts, 20-50 evaluations and then the SLP: 0.12-0.37; docs/history/gradient_design.md)."""
    from scipy.optimize import least_squares

    def fun(k):
        return sample_errors(p, k, deltas, offset)[0].ravel()

    def jac(k):  # the residuals' evaluation is cached by linear_gains: the Jacobian costs nothing more
        return sample_errors(p, k, deltas, offset)[1].reshape(-1, len(k))

    x0 = np.clip(np.asarray(k0, float), lo, hi)
    inner = (x0 > lo) & (x0 < hi)  # least_squares wants a strictly feasible start
    x0 = np.where(inner, x0, np.clip(x0, lo + 1e-9, hi - 1e-9))
    res = least_squares(fun, x0, jac=jac, bounds=(lo, hi), method="trf", max_nfev=evaluations)
    return np.clip(res.x, lo, hi)


def opening_penalty(p: _Problem, trust: float | None = None):
    """k -> max(0, e(k) - trust): the linear engine's error estimate e (its predicted contact
    opening, granwork.measure.errors.linear_estimate) beyond ``trust`` (default LINEAR_TRUST), the
    screen's penalty (granwork.design.ports). As a :func:`descend` penalty it keeps a linear search
    where the linear gains are MD's: a linear-only search otherwise ends where contacts open
    (polycomputation, 4 random starts and hops, 30 s: linear F 0.06 at an estimate of 1.8).
    Each call is one linear evaluation (counted in ``p.linear_runs``)."""
    from granwork.evaluation import evaluate
    from granwork.measure.errors import LINEAR_TRUST
    limit = LINEAR_TRUST if trust is None else trust

    def penalty(k: np.ndarray) -> float:
        p.linear_runs += 1
        ev = evaluate(p.at(k), p.model, p.omegas, p.linear)
        est = max(ev.error_estimate.values()) if ev.ok and ev.error_estimate else math.inf
        return max(0.0, est - limit)
    return penalty


def make_starts(k: np.ndarray, count: int, rng: np.random.Generator, lo=K_MIN, hi=K_MAX) -> list[tuple[str, np.ndarray]]:
    """``count`` starts ``[(kind, k [n])]``: ``k`` itself, then uniform random stiffnesses in [1, 10]
    (clipped to ``[lo, hi]``; the default box leaves the draws as they were)."""
    return [("material", k)] + [("random", np.clip(rng.uniform(K_MIN, K_MAX, size=len(k)), lo, hi))
                                for _ in range(count - 1)]


def hop(k: np.ndarray, sigma: float, rng: np.random.Generator, lo=K_MIN, hi=K_MAX) -> np.ndarray:
    """A perturbed restart of ``k`` ``[n]``: every stiffness plus N(0, s), s = sigma 2^u with u uniform
    in [-1, 1] (one scale per hop: a fixed scale was worse, see the module docstring), clipped to [lo, hi]."""
    scale = sigma * 2.0 ** rng.uniform(-1.0, 1.0)
    return np.clip(k + rng.normal(0.0, scale, size=len(k)), lo, hi)


def redraw_hop(k: np.ndarray, rng: np.random.Generator, lo=K_MIN, hi=K_MAX) -> np.ndarray:
    """A restart of ``k`` ``[n]`` that redraws m stiffnesses (m uniform in REDRAW, the disks chosen
    uniformly) from U[1, 10], clipped to [lo, hi], and keeps the others: a few large moves where the
    default hop makes many small ones (docs/history/gradient_design.md: three or eight disks redrawn left the
    corner in the linear model 4 and 2 times in 40, the default hop 2)."""
    m = min(len(k), int(rng.integers(REDRAW[0], REDRAW[1] + 1)))
    pick = rng.choice(len(k), size=m, replace=False)
    out = np.array(k, float)
    out[pick] = rng.uniform(K_MIN, K_MAX, size=m)
    return np.clip(out, lo, hi)


def split_hop(k: np.ndarray, sigma: float, rng: np.random.Generator, lo=K_MIN, hi=K_MAX) -> np.ndarray:
    """A restart of ``k`` ``[n]`` that splits the disks tied at the upper bound: of the t disks
    within 1e-9 of ``hi`` (t >= 2), m (uniform in [1, t // 2]) chosen uniformly are redrawn from
    U[1, 10] (clipped to [lo, hi]), the others kept. Why: the search's corners are groups of equal
    touching disks at 10, where under the published mixing law moving one disk jumps its contacts
    from k to about k/2, so no descent leaves them (docs/history/gradient_design.md). With fewer than two disks at
    the bound it is :func:`hop`."""
    top = np.flatnonzero(np.asarray(k) >= np.asarray(hi) - 1e-9)
    if len(top) < 2:
        return hop(k, sigma, rng, lo, hi)
    m = int(rng.integers(1, len(top) // 2 + 1))
    pick = rng.choice(top, size=m, replace=False)
    out = np.array(k, float)
    out[pick] = rng.uniform(K_MIN, K_MAX, size=m)
    return np.clip(out, lo, hi)


def _offset(p: _Problem, k: np.ndarray, md) -> np.ndarray:
    lin = p.linear_gains(k, False)[0]
    return np.zeros_like(lin) if md is None else md - lin


def refine(p: _Problem, k0: np.ndarray, deltas: np.ndarray, rounds: int, steps: int, t_start: float,
           max_seconds: float, history: list, label, robust: bool = False, log=None):
    """MD-checked trust-region rounds of :func:`descend` from ``k0``; returns the best point MD saw as
    ``(k, md Score, V)`` (V MD-corrected: with the offset measured at that point)."""
    def record(kind, k, md_score, v, trust):
        lin = p.score(p.linear_gains(k, False)[0])
        row = {"round": len(history), "kind": kind, "start": label, "linear": float(np.max(lin.minimax)),
               "linear_F": float(np.max(lin.published)), "md": float(np.max(md_score.minimax)),
               "md_F": float(np.max(md_score.published)), "value": v, "trust": trust,
               "seconds": round(time.perf_counter() - t_start, 3)}
        history.append(row)
        if log:
            log(row)

    md = p.md_gains(k0)
    cur, cur_md = k0, p.score(md)
    offset = _offset(p, k0, md)
    cur_v = value(p, k0, deltas, offset) if md is not None else math.inf
    record("refine-start", k0, cur_md, cur_v, None)
    best = (cur, cur_md, cur_v)
    trust = TRUST0
    for _ in range(rounds):
        if trust < TRUST_MIN or time.perf_counter() - t_start > max_seconds:
            break
        k_lo, k_hi = p.k_bounds
        lo, hi = np.maximum(k_lo, cur - trust), np.minimum(k_hi, cur + trust)
        k_new, _ = descend(p, cur, deltas, offset, lo, hi, steps)
        md_new = p.md_gains(k_new)
        new_md = p.score(md_new)
        off_new = _offset(p, k_new, md_new)
        v_new = value(p, k_new, deltas, off_new) if md_new is not None else math.inf
        record("refine", k_new, new_md, v_new, trust)
        if v_new < cur_v:
            cur, cur_md, cur_v, offset = k_new, new_md, v_new, off_new
            trust = min(2 * trust, TRUST0)
        else:
            trust /= 2
        if _rank(new_md, v_new, robust) < _rank(best[1], best[2], robust):
            best = (k_new, new_md, v_new)
    return best


def _rank(md_score, v: float, robust: bool) -> tuple:
    return (v, *md_score.key) if robust else (*md_score.key, v)


def polish_multistart(material: Material, model: Model, objectives, starts: int = 4, hops: int = 200,
                      seed: int = 0, perturb: float = HOP_SIGMA, robust: float | None = None, samples: int = 8,
                      linear_steps: int = 300, rounds: int = 6, steps: int = 30,
                      stop: float = STOP, grid: float | None = None, max_seconds: float = 120.0,
                      md_engine=None, linear_engine=None, log=None, guard: bool = False,
                      abandon: bool = False, least_squares: int = 0, stall: int = 0,
                      untie: bool = False, hop_kind: str = "perturb", chains: int = 1) -> MultistartResult:
    """Multistart polish with perturbed restarts of ``material`` for ``objectives`` (module docstring).

    ``starts`` linear descents (the material, then random), then up to ``hops`` perturbed restarts
    (scale ``perturb``) of the best linear point, each kept when it lowers V; the linear search ends
    early when V < ``stop`` or after ``LINEAR_SHARE`` of ``max_seconds``. ``seed`` draws the starts,
    the hops and (first) the robust samples. ``max_seconds`` bounds the whole polish.

    ``abandon``: a hop still above ``ABANDON[1]`` x the best V after ``ABANDON[0]`` SLP iterations
    stops there (the 200 hops in about 0.6 of the time; measured no better in F, docs/history/gradient_design.md). ``guard``: every
    descent accepts steps on V plus :func:`opening_penalty` (as polish_linear's guard); measured
    worse here (docs/history/gradient_design.md): the MD-checked search's best designs have predicted openings of
    0.46-1.11 where MD agrees with the offset-corrected gains, and the guard keeps it out of them.
    ``least_squares``, ``stall``: module docstring, step 2 (0: off, the search before issue 10).
    ``untie``: every clip and bound of the search (LP boxes, starts, hops, restarts, least squares,
    refinement, robust samples) is :func:`untied_bounds` instead of [1, 10], so no two disks become
    exactly equal at a bound; the result is the material as found (the grid search is unchanged).
    ``hop_kind``: ``"perturb"`` every hop is :func:`hop`; ``"redraw"`` / ``"split"``: every second
    hop (the 2nd, 4th, ...) is :func:`redraw_hop` / :func:`split_hop` instead, the others :func:`hop`.
    ``chains``: steps 1-2 run as that many independent chains at once, chain 0 here with ``seed``'s
    generator (so ``chains = 1`` is the search as before), chain c in a child process with
    ``default_rng([seed, c])``, each with the whole work bound (``starts``, ``hops``) and the time
    bound; the chain whose best ranks first (MD F, then V; ties to the lower chain) is refined.
    A chain whose process fails, or has no result CHAIN_GRACE seconds after the search's share of
    the time bound, is left out (its row in ``chains`` says why), and so are the others once chain
    0 reaches ``stop``; ``log`` sees chain 0 alone. The children are spawned: a script calling
    this with ``chains > 1`` needs multiprocessing's ``if __name__ == "__main__":`` guard.
    Why: a chain leaves the 0.10-0.12 corner only by a rare hop, late (descents 66-135 of 204 in
    the runs that reached 0.05), and shorter chains (``stall``) did not escape more often, so the
    chance of a run is that of its best full-length chain: independent chains on the other core.
    """
    if chains < 1:
        raise ValueError(f"chains must be at least 1, got {chains}")
    if hop_kind not in HOP_KINDS:
        raise ValueError(f"hop_kind must be one of {HOP_KINDS}, got {hop_kind!r}")
    t_start = time.perf_counter()
    rng = np.random.default_rng(seed)
    p = _Problem(material, model, objectives, md_engine, linear_engine)
    k_orig = material.k.copy()
    n = len(k_orig)
    is_robust = robust is not None
    deltas = perturbation_samples(n, robust, samples, rng) if is_robust else np.zeros((1, n))
    md0 = p.md_gains(k_orig)
    before = {"md": p.score(md0), "linear": p.score(p.linear_gains(k_orig, False)[0])}
    off0 = _offset(p, k_orig, md0)
    v_before = value(p, k_orig, deltas, off0) if md0 is not None else math.inf
    history: list[dict] = [{"round": 0, "kind": "start", "start": None, "linear": float(before["linear"].minimax.max()),
                            "linear_F": float(before["linear"].published.max()), "md": float(before["md"].minimax.max()),
                            "md_F": float(before["md"].published.max()), "value": v_before, "trust": None,
                            "seconds": round(time.perf_counter() - t_start, 3)}]
    if untie:
        p.k_bounds = untied_bounds(n)  # read by sample_errors and refine
    opts = dict(starts=starts, hops=hops, perturb=perturb, linear_steps=linear_steps, stop=stop,
                guard=guard, abandon=abandon, least_squares=least_squares, stall=stall, hop_kind=hop_kind,
                share=LINEAR_SHARE * max_seconds)
    jobs, pool = [], None
    if chains > 1:  # the other chains in their own processes, started before chain 0 runs here
        # spawn, not fork: this process holds an MPI/LAMMPS instance; a child makes its own. (A
        # script calling this needs multiprocessing's `if __name__ == "__main__":` guard.)
        pool = multiprocessing.get_context("spawn").Pool(processes=chains - 1)
        child_md = None if getattr(md_engine, "name", None) == "lammps" else md_engine
        # the caller's start in wall-clock time: a child's clock is the caller's, its spawn included
        wall_start = time.time() - (time.perf_counter() - t_start)
        jobs = [pool.apply_async(_chain_worker, (dict(
            material=material, model=model, objectives=tuple(objectives), md_engine=child_md,
            linear_engine=linear_engine, k_bounds=p.k_bounds, md0=md0, off0=off0, v_before=v_before,
            deltas=deltas, seed=[seed, c], opts=opts, wall_start=wall_start),)) for c in range(1, chains)]
    failed: dict[int, str] = {}
    try:
        results = [_chain(p, k_orig, md0, off0, v_before, deltas, rng, opts, t_start, log)]
        for c, j in enumerate(jobs, start=1):
            results.append(_chain_result(j, results[0]["best"][2] < stop,
                                         opts["share"] - (time.perf_counter() - t_start)))
            if isinstance(results[-1], str):
                failed[c], results[-1] = results[-1], None
    finally:
        if pool is not None:
            pool.terminate()  # what is still running is not waited for
            pool.join()
    chain_rows = []
    for c, r in enumerate(results):
        if r is None:
            chain_rows.append({"chain": c, "seed": [seed, c], "failed": failed[c]})
            continue
        _, bmd, bv = r["best"]
        chain_rows.append({"chain": c, "seed": seed if c == 0 else [seed, c], "descents": len(r["trace"]),
                           "iterations": r["iterations"], "md_runs": r["md_runs"], "linear_runs": r["linear_runs"],
                           "best": bv, "best_F": bmd.key[0]})
    # the winner: the command's ranking (MD F, then the worst error; robust: V), ties to the lower chain
    done = [c for c, r in enumerate(results) if r is not None]
    win = min(done, key=lambda c: (_rank(results[c]["best"][1], results[c]["best"][2], is_robust), c))
    best, rows, trace = results[win]["best"], results[win]["rows"], results[win]["trace"]
    for r in rows:
        r["chain"] = win
    p.md_runs += sum(r["md_runs"] for r in results[1:] if r is not None)
    p.linear_runs += sum(r["linear_runs"] for r in results[1:] if r is not None)
    if not results[win]["moved"]:
        best = (k_orig, before["md"], v_before)
    else:
        got = refine(p, best[0], deltas, rounds, steps, t_start, max_seconds, history, "search", is_robust, log)
        if _rank(got[1], got[2], is_robust) < _rank(best[1], best[2], is_robust):
            best = got
    k_best, md_best, v_best = best
    after = {"md": md_best, "linear": p.score(p.linear_gains(k_best, False)[0])}
    res = MultistartResult(material, p.at(k_best), before, after, history,
                           improvements=[{a: b for a, b in r.items() if a != "k"} for r in rows], trace=trace,
                           chains=chain_rows)
    if is_robust:
        res.robust = {"sigma": robust, "samples": samples, "before": v_before, "after": v_best}
    if grid:
        best_grid = None
        # the polished point and the search's two previous improvements: a sharp optimum rounds badly
        for k_cont in [k_best] + [r["k"] for r in rows[-3:-1]]:
            g = grid_search(p, k_cont, grid, log=log, history=history, t_start=t_start)
            if best_grid is None or g["after"]["md"].key < best_grid["after"]["md"].key:
                best_grid = g
        res.grid = best_grid
    res.seconds = time.perf_counter() - t_start
    res.md_runs, res.linear_runs = p.md_runs, p.linear_runs
    return res


def _chain(p: _Problem, k_orig: np.ndarray, md0, off0: np.ndarray, v_before: float, deltas: np.ndarray,
           rng: np.random.Generator, opts: dict, t_start: float, log=None) -> dict:
    """One chain of the search (module docstring, steps 1-3) from ``k_orig`` (its MD gains
    ``md0``, their offset ``off0`` and value ``v_before``, as the caller measured them): the
    starts, then the hops of the best MD-confirmed point, until ``opts["hops"]`` or
    ``opts["share"]`` seconds after ``t_start``. Returns {"best": (k, md Score, V), "rows":
    improvements, "trace", "iterations", "md_runs", "linear_runs"} (the runs this chain made on
    ``p``)."""
    md_runs0, linear_runs0 = p.md_runs, p.linear_runs
    starts, hops, perturb, stop = opts["starts"], opts["hops"], opts["perturb"], opts["stop"]
    linear_steps, abandon, least_squares = opts["linear_steps"], opts["abandon"], opts["least_squares"]
    stall, hop_kind = opts["stall"], opts["hop_kind"]
    n, box = len(k_orig), p.k_bounds
    before_md = p.score(md0)
    rows: list[dict] = []  # every MD-confirmed improvement of the search, in order
    trace: list[dict] = []  # after each descent: the best MD-corrected V so far (the convergence curve)
    iterations = 0
    # the search's state: the best MD-confirmed point, its MD score, its offset and its MD-corrected V
    best = (k_orig, before_md, v_before)
    best_off = off0
    pen = opening_penalty(p) if opts["guard"] else None

    # the chain of hops' state (``stall``: one that stops improving is restarted from a new random
    # start; the search's best above is kept across those restarts): its best point, MD score, V, offset
    chain = {"k": k_orig, "md": before_md, "v": v_before, "off": off0, "since": 0}

    def run(kind, k0, idx, offset):
        nonlocal iterations, best, best_off
        it: list[float] = []
        give_up = (ABANDON[0], ABANDON[1] * chain["v"]) if abandon and kind == "hop" else None
        if least_squares:
            k0 = least_squares_stage(p, k0, deltas, offset, *box, least_squares)
        k, v_lin = descend(p, k0, deltas, offset, *box, linear_steps, it, penalty=pen, abandon=give_up)
        iterations += len(it)
        row = {"descent": idx, "kind": kind, "iterations": iterations, "candidate": v_lin, "md": None}
        chain["since"] += 1
        if v_lin < chain["v"]:  # looks better with the offset it was optimised with: MD decides
            md = p.md_gains(k)
            if md is not None:
                off = _offset(p, k, md)
                v = value(p, k, deltas, off)
                row["md"] = v
                if v < chain["v"]:
                    if v < chain["v"] - STALL_GAIN:
                        chain["since"] = 0
                    chain.update(k=k, md=p.score(md), v=v, off=off)
                if v < best[2]:
                    best, best_off = (k, p.score(md), v), off
                    rows.append({"k": k, "descent": idx, "kind": kind, "linear_value": v_lin, "value": v,
                                 "md_F": best[1].key[0], "iterations": len(it)})
                    if log:
                        log({"kind": kind, "descent": idx, "linear_value": round(v_lin, 6), "md_value": round(v, 6),
                             "md_F": best[1].key[0], "iterations": iterations,
                             "seconds": round(time.perf_counter() - t_start, 3)})
        row.update(best=best[2], best_F=best[1].key[0], seconds=round(time.perf_counter() - t_start, 3))
        trace.append(row)

    def searching():
        return time.perf_counter() - t_start < opts["share"] and best[2] >= stop

    zero = np.zeros_like(off0)
    for idx, (kind, k0) in enumerate(make_starts(_split_equal_neighbours(p, k_orig), starts, rng, *box)):
        if idx and not searching():
            break
        run(kind, k0, idx, off0 if kind == "material" else zero)
    chain["since"] = 0
    for h in range(hops):
        if not searching():
            break
        if stall and chain["since"] >= stall:  # this chain's corner holds: a fresh random start
            chain.update(k=None, md=None, v=math.inf, off=zero, since=0)
            run("restart", np.clip(rng.uniform(K_MIN, K_MAX, size=n), *box), len(trace), zero)
            continue
        if chain["k"] is None:  # the restart's MD run failed: another
            chain["since"] = stall
            continue
        if hop_kind == "perturb" or h % 2 == 0:
            run("hop", hop(chain["k"], perturb, rng, *box), len(trace), chain["off"])
        elif hop_kind == "redraw":
            run("redraw", redraw_hop(chain["k"], rng, *box), len(trace), chain["off"])
        else:
            run("split", split_hop(chain["k"], perturb, rng, *box), len(trace), chain["off"])
    return {"best": best, "moved": best[0] is not k_orig, "rows": rows, "trace": trace, "iterations": iterations,
            "md_runs": p.md_runs - md_runs0, "linear_runs": p.linear_runs - linear_runs0}


def _chain_result(job, done: bool, left: float) -> dict | str:
    """The result of another process's chain (``job``, an AsyncResult), or why there is none: not
    waited for where chain 0 is ``done`` (it reached ``stop``: no chain ranks above it), no result
    CHAIN_GRACE seconds after the ``left`` seconds of its share of the time bound, or its error."""
    if done:
        return "not waited for: chain 0 reached the stop value"
    try:
        return job.get(timeout=max(0.0, left) + CHAIN_GRACE)
    except multiprocessing.TimeoutError:
        return f"left out: no result {CHAIN_GRACE:g} s after its share of the time bound"
    except Exception as err:  # the chain's process failed: the others' results stand
        return "left out: " + (f"{type(err).__name__}: {err}".splitlines() or [type(err).__name__])[0]


def _chain_worker(job: dict) -> dict:
    """:func:`_chain` in a child process (``chains``): its own problem, engines and generator
    ``default_rng(job["seed"])``; its clock the caller's (``job["wall_start"]``, wall-clock time)."""
    t_start = time.perf_counter() - (time.time() - job["wall_start"])
    p = _Problem(job["material"], job["model"], job["objectives"], job["md_engine"], job["linear_engine"])
    p.k_bounds = job["k_bounds"]
    rng = np.random.default_rng(job["seed"])
    return _chain(p, job["material"].k.copy(), job["md0"], job["off0"], job["v_before"], job["deltas"], rng,
                  job["opts"], t_start)


def linear_grid_search(p: _Problem, k: np.ndarray, step: float, offset: np.ndarray, passes: int = 10):
    """Coordinate search on the ``step`` grid from ``snap(k)``, scored by the linear engine plus
    ``offset`` alone (polish.grid_search's moves, without MD): first improvement of the worst error
    accepted, until a pass finds none. Returns (k on the grid, worst error)."""
    from granwork.design.polish import grid_pass, snap
    k = snap(k, step)
    f = float(np.abs(p.targets - p.linear_gains(k, False)[0] - offset).max())
    for _ in range(passes):
        k, f, moved = grid_pass(p, k, step, offset, f)
        if not moved:
            break
    return k, f


def polish_linear(material: Material, model: Model, objectives, offset: np.ndarray | None = None,
                  iterations: int = 100, grid: float | None = None, hops: int = 0, rng=None,
                  perturb: float = HOP_SIGMA, linear_engine=None,
                  guard: bool = False) -> tuple[Material, int, float]:
    """A linear-only polish (no MD): :func:`descend` from the material, ``hops`` perturbed restarts
    (``rng`` draws them), then (``grid``) :func:`linear_grid_search`. ``offset`` ``[k_obj, 4]`` is
    added to the linear gains (e.g. MD minus linear at the start). ``guard``: the descents'
    penalty is :func:`opening_penalty` (the value returned includes it). Returns (material, linear
    evaluations made, worst error of the result); used by memetic evolution."""
    p = _Problem(material, model, objectives, None, linear_engine)
    n = len(material.k)
    off = np.zeros((len(p.targets), 4)) if offset is None else np.asarray(offset, float)
    box = p.k_bounds
    deltas = np.zeros((1, n))
    pen = opening_penalty(p) if guard else None
    k, v = descend(p, _split_equal_neighbours(p, material.k.copy()), deltas, off, *box, iterations, penalty=pen)
    for _ in range(hops):
        kn, vn = descend(p, hop(k, perturb, rng), deltas, off, *box, iterations, penalty=pen)
        if vn < v:
            k, v = kn, vn
    if grid:
        k, v = linear_grid_search(p, k, grid, off)
    return p.at(k), p.linear_runs, v
