"""Polish a material: local minimax optimisation of its gate objectives with exact gradients.

The published F of an objective is ``max_c |t_c - G_c|`` on rounded gains: piecewise constant, no
use to a gradient. The polish minimises the epigraph form of the minimax on unrounded gains,

    min t  s.t.  -t <= t_jc - (G_jc(k) + D_jc) <= t  for every objective j and case c,  1 <= k <= 10,

with G the linear engine's gains (exact Jacobian from granwork.linear.gradient) and D = G_MD - G_linear
at the last point MD scored: the MD-minus-linear offset, refreshed after every round of a few SLSQP
iterations, so that what improves is the MD gate. Each round is confined to a trust box around its
start; a round whose end MD scores worse is rejected and the box halved. MD (the caller's engine,
LAMMPS by default) scores every round: the result is the best material MD has seen.

``mixing = "published"``: k_ij = k_i for two equal disks in contact, a jump to ~k/2 as soon as they
differ (granwork.linear.gradient). The continuous polish starts with exactly equal neighbours moved
apart by 1e-6 (the published law is then the series law there, smooth); MD scores that start too,
and the original stays a candidate, so a polish never reports worse than its input.

``grid``: then a grid-aware search. The continuous result rounded to the grid, then coordinate moves
of +-grid, each scored with the linear engine plus the offset at the pass's start (MD-refreshed
after each pass), first improvement of the unrounded minimax accepted, until a pass finds none.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from granwork.linear import gradient as lineargrad
from granwork.evaluation import engine_gains, evaluate
from granwork.linear.engine import LinearEngine
from granwork.system.material import K_MAX, K_MIN, Material
from granwork.system.model import Model
from granwork.measure.score import GATES, gate_fitness

TRUST0 = 1.0  # first trust box half-width in k; MD decides whether it was too large
TRUST_MIN = 1e-3
EQUAL_SPLIT = 1e-6


@dataclass
class Score:
    """One material scored by one engine: gains ``[k, 4]`` per objective, published F ``[k]``
    (rounded gains) and the unrounded minimax error ``[k]``; ``None`` gains: the run failed."""
    gains: np.ndarray | None
    published: np.ndarray
    minimax: np.ndarray

    @property
    def key(self) -> tuple[float, float]:
        """Order of preference: published max F first, then the unrounded worst error."""
        return float(np.max(self.published)), float(np.max(self.minimax))

    def to_dict(self, labels) -> dict:
        if self.gains is None:
            return {"status": "failed"}
        return {"status": "ok", "F": float(np.max(self.published)), "minimax": float(np.max(self.minimax)),
                "objectives": {lab: {"F": float(f), "minimax": float(e), "gains": [float(v) for v in g]}
                               for lab, f, e, g in zip(labels, self.published, self.minimax, self.gains)}}


@dataclass
class PolishResult:
    start: Material
    material: Material  # the continuous polish (the best MD saw)
    before: dict  # {"md": Score, "linear": Score}
    after: dict
    history: list[dict] = field(default_factory=list)  # one row per round: linear and MD max errors
    grid: dict | None = None  # {"step", "material", "rounded": {...}, "after": {...}}
    seconds: float = 0.0
    md_runs: int = 0
    linear_runs: int = 0


def _score(gains, targets, decimals) -> Score:
    if gains is None:
        k = len(targets)
        return Score(None, np.full(k, math.inf), np.full(k, math.inf))
    pub = np.array([gate_fitness(g, gate, decimals) for g, gate in zip(gains, _gates(targets))])
    return Score(np.asarray(gains, float), pub, np.abs(targets - gains).max(axis=1))


def _gates(targets):
    by_table = {tuple(float(v) for v in t): g for g, t in GATES.items()}
    return [by_table[tuple(float(v) for v in row)] for row in targets]


class _Problem:
    """The objectives of one material's ports and model, evaluated at any stiffness vector."""

    def __init__(self, material: Material, model: Model, objectives, md_engine=None, linear_engine=None):
        self.material = material
        self.model = model
        self.objectives = tuple(objectives)
        self.labels = [o.label for o in self.objectives]
        self.drives = [o.drive(material.omega, model.omega) for o in self.objectives]
        self.omegas = list(dict.fromkeys(self.drives))
        self.rows = [self.omegas.index(w) for w in self.drives]
        self.targets = np.array([GATES[o.gate] for o in self.objectives], float)  # [k, 4]
        self.md_engine = md_engine
        self.linear = linear_engine or LinearEngine()
        self.md_runs = 0
        self.linear_runs = 0
        self._last = None
        # the box a search keeps the stiffnesses in ([n] each; multistart's ``untie`` sets per-disk ones)
        n = len(material.k)
        self.k_bounds = (np.full(n, K_MIN), np.full(n, K_MAX))

    def at(self, k: np.ndarray) -> Material:
        return self.material.with_(stiffness=[float(v) for v in np.clip(k, K_MIN, K_MAX)])

    def linear_gains(self, k: np.ndarray, jacobian: bool = True):
        """Gains ``[k_obj, 4]`` and Jacobian ``[k_obj, 4, n]`` (None without ``jacobian``)."""
        key = (tuple(k), jacobian)
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        self.linear_runs += 1
        m = self.at(k)
        if jacobian:
            g, jac = lineargrad.material_gains_and_jacobian(m, self.model, self.omegas, self.linear)
            out = g[self.rows], jac[self.rows]
        else:
            maps, _ = engine_gains(self.linear, m, self.model, self.omegas)
            out = np.stack([maps[w][:, 0] for w in self.drives]), None
        self._last = (key, out)
        return out

    def md_gains(self, k: np.ndarray):
        self.md_runs += 1
        ev = evaluate(self.at(k), self.model, self.omegas, self.md_engine)
        return np.stack([ev.gains[w] for w in self.drives]) if ev.ok else None

    def score(self, gains) -> Score:
        return _score(gains, self.targets, self.model.rounding)


def _split_equal_neighbours(problem: _Problem, k: np.ndarray) -> np.ndarray:
    """``k`` with every exactly-equal contacting pair made unequal by ``EQUAL_SPLIT`` per disk index
    (the published law's jump is taken once, at the start, where MD scores it)."""
    if problem.model.mixing != "published":
        return k
    from granwork.linear import packing as linear
    pos = problem.linear.relax(problem.at(k), problem.model).relaxed
    lat = problem.material.lattice
    i, j, *_ = linear.contacts(pos, lat.diameter, lat.lx, lat.ly)
    if not np.any(k[i] == k[j]):
        return k
    s = EQUAL_SPLIT * np.arange(1, len(k) + 1) / len(k)
    return np.where(k + s > K_MAX, k - s, k + s)


def _round(problem: _Problem, k0: np.ndarray, offset: np.ndarray, trust: float, steps: int):
    """One round of SLSQP on the epigraph problem in the box |k - k0| <= trust; returns (k, t)."""
    n = len(k0)
    targets = problem.targets.ravel()

    def resid(x):  # t_c - (G + D), [k_obj * 4], and its Jacobian [k_obj * 4, n]
        g, jac = problem.linear_gains(x[:n])
        return targets - (g.ravel() + offset.ravel()), -jac.reshape(len(targets), n)

    def cons(x):
        r, _ = resid(x)
        return np.concatenate([x[n] - r, x[n] + r])

    def cons_jac(x):
        _, dr = resid(x)
        ones = np.ones((len(targets), 1))
        return np.block([[-dr, ones], [dr, ones]])

    lo = np.maximum(K_MIN, k0 - trust)
    hi = np.minimum(K_MAX, k0 + trust)
    t0 = float(np.abs(resid(np.append(k0, 0.0))[0]).max())
    res = minimize(lambda x: x[n], np.append(k0, t0), jac=lambda x: np.eye(n + 1)[n], method="SLSQP",
                   bounds=list(zip(lo, hi)) + [(0.0, None)],
                   constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                   options={"maxiter": steps, "ftol": 1e-10})
    return np.clip(res.x[:n], lo, hi), float(res.x[n])


def polish(material: Material, model: Model, objectives, rounds: int = 12, steps: int = 8,
           grid: float | None = None, md_engine=None, linear_engine=None, max_seconds: float = math.inf,
           log=None) -> PolishResult:
    """Polish ``material``'s stiffnesses for ``objectives`` (``granwork.measure.objectives.Objective``).

    ``rounds`` MD-checked rounds of at most ``steps`` SLSQP iterations each (the offset refreshed
    between rounds); ``grid`` (e.g. 0.1) adds the grid-aware search. ``md_engine``: the checking
    engine handed to ``granwork.evaluation.evaluate`` (None: the shared LAMMPS engine).
    ``log(row)`` is called with each history row.
    """
    t_start = time.perf_counter()
    p = _Problem(material, model, objectives, md_engine, linear_engine)
    k_orig = material.k.copy()
    md0 = p.md_gains(k_orig)
    before = {"md": p.score(md0), "linear": p.score(p.linear_gains(k_orig, False)[0])}
    history: list[dict] = []

    def record(kind, k, lin, md, trust):
        row = {"round": len(history), "kind": kind, "linear": float(np.max(lin.minimax)),
               "linear_F": float(np.max(lin.published)), "md": float(np.max(md.minimax)),
               "md_F": float(np.max(md.published)), "trust": trust,
               "seconds": round(time.perf_counter() - t_start, 3)}
        history.append(row)
        if log:
            log(row)

    record("start", k_orig, before["linear"], before["md"], None)
    best_k, best_md = k_orig, before["md"]
    cur = _split_equal_neighbours(p, k_orig)
    if cur is not k_orig:
        md_cur = p.md_gains(cur)
        cur_md = p.score(md_cur)
        record("split", cur, p.score(p.linear_gains(cur, False)[0]), cur_md, None)
        if cur_md.key < best_md.key:
            best_k, best_md = cur, cur_md
    else:
        md_cur, cur_md = md0, before["md"]
    if md_cur is None:  # MD cannot score the start: nothing to correct the linear model with
        md_cur = p.linear_gains(cur, False)[0]
    offset = md_cur - p.linear_gains(cur, False)[0]
    trust = TRUST0
    for _ in range(rounds):
        if trust < TRUST_MIN or time.perf_counter() - t_start > max_seconds:
            break
        k_new, _ = _round(p, cur, offset, trust, steps)
        md_new = p.md_gains(k_new)
        new_md = p.score(md_new)
        lin_new = p.linear_gains(k_new, False)[0]
        record("round", k_new, p.score(lin_new), new_md, trust)
        if md_new is not None and new_md.minimax.max() < cur_md.minimax.max():
            cur, cur_md = k_new, new_md
            offset = md_new - lin_new
            trust = min(2 * trust, TRUST0)
        else:
            trust /= 2
        if new_md.key < best_md.key:
            best_k, best_md = k_new, new_md
    result_m = p.at(best_k)
    after = {"md": best_md, "linear": p.score(p.linear_gains(best_k, False)[0])}
    res = PolishResult(material, result_m, before, after, history)
    if grid:
        res.grid = grid_search(p, best_k, grid, log=log, history=history, t_start=t_start)
    res.seconds = time.perf_counter() - t_start
    res.md_runs, res.linear_runs = p.md_runs, p.linear_runs
    return res


def snap(k: np.ndarray, step: float) -> np.ndarray:
    """``k`` rounded to the nearest multiple of ``step`` inside [K_MIN, K_MAX] (12 decimals kept,
    so 61 * 0.1 is the 6.1 a material file holds)."""
    lo, hi = math.ceil(K_MIN / step - 1e-9), math.floor(K_MAX / step + 1e-9)
    return np.round(np.clip(np.round(k / step), lo, hi) * step, 12)


def grid_pass(p: _Problem, k: np.ndarray, step: float, offset: np.ndarray, f: float):
    """One pass of first-improvement coordinate moves of +-``step`` within [1, 10], scored by the
    linear gains plus ``offset``: (k, its worst error, whether any move was taken)."""
    moved = False
    for i in range(len(k)):
        for delta in (step, -step):
            trial = k.copy()
            trial[i] = np.round(trial[i] + delta, 12)
            if not K_MIN - 1e-9 <= trial[i] <= K_MAX + 1e-9:
                continue
            ft = float(np.abs(p.targets - p.linear_gains(trial, False)[0] - offset).max())
            if ft < f - 1e-12:
                k, f, moved = trial, ft, True
                break
    return k, f, moved


def grid_search(p: _Problem, k_cont: np.ndarray, step: float, passes: int = 6, log=None, history=None,
                t_start=None) -> dict:
    """Coordinate search on the ``step`` grid from the rounded continuous result (module docstring)."""
    t_start = t_start if t_start is not None else time.perf_counter()
    k = snap(k_cont, step)
    md = p.md_gains(k)
    rounded = {"md": p.score(md), "linear": p.score(p.linear_gains(k, False)[0])}
    best_k, best_md = k, rounded["md"]
    if history is not None:
        history.append({"round": len(history), "kind": "grid-rounded", "linear": float(rounded["linear"].minimax.max()),
                        "linear_F": float(rounded["linear"].published.max()), "md": float(best_md.minimax.max()),
                        "md_F": float(best_md.published.max()), "trust": step,
                        "seconds": round(time.perf_counter() - t_start, 3)})
        if log:
            log(history[-1])
    for _ in range(passes):
        lin = p.linear_gains(k, False)[0]
        offset = (md if md is not None else lin) - lin
        f = float(np.abs(p.targets - lin - offset).max())
        k, f, moved = grid_pass(p, k, step, offset, f)
        if not moved:
            break
        md = p.md_gains(k)
        score = p.score(md)
        if history is not None:
            lin_s = p.score(p.linear_gains(k, False)[0])
            history.append({"round": len(history), "kind": "grid-pass", "linear": float(lin_s.minimax.max()),
                            "linear_F": float(lin_s.published.max()), "md": float(score.minimax.max()),
                            "md_F": float(score.published.max()), "trust": step,
                            "seconds": round(time.perf_counter() - t_start, 3)})
            if log:
                log(history[-1])
        if score.key < best_md.key:
            best_k, best_md = k, score
        elif md is None:
            break
    return {"step": step, "material": p.at(best_k), "rounded": rounded,
            "after": {"md": best_md, "linear": p.score(p.linear_gains(best_k, False)[0])}}
