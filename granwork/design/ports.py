"""Which input ports to polish: a linear screen of the candidate (input1, input2) pairs.

A polish moves the stiffnesses only, and the ports decide what it can reach (polycomputation on
5 x 6, one random stiffness set, the same MD-checked polish: ports (29, 2) 0.04, (28, 1) 0.24).
The relaxed packing does not depend on the ports (granwork.linear.engine caches it by the
stiffnesses), so a pair costs one linear steady state per evaluation and a short trust-region
descent (:func:`granwork.design.multistart.descend`) per start.

The screen: every candidate pair (:func:`candidate_pairs`: never the source or the output; unordered
when every objective's gate is symmetric in its inputs and the input phase is 0 or pi, ordered
otherwise) descends ``steps`` SLP iterations from each start (the material's stiffnesses, then
``starts - 1`` uniform random stiffness sets drawn once from ``seed`` and shared by all pairs),
linear gains only, no MD offset (the offset is a property of one pair). The proxy of a pair is its
best worst gain error V over the starts, plus ``max(0, e - LINEAR_TRUST)`` where e is the linear
engine's own error estimate at that point (the predicted contact opening: beyond it MD departs
from the linear gains, granwork.measure.errors.LINEAR_TRUST). Ties go to the pair, so a seed gives
one ranking on every machine.
"""
from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass

import numpy as np

from granwork.errors import InputError
from granwork.measure.errors import LINEAR_TRUST
from granwork.measure.score import GATES
from granwork.system.material import K_MAX, K_MIN, Material
from granwork.system.model import Model

SCREEN_STEPS = 10  # SLP iterations per start in the screen (measured: docs/history/gradient_design.md)


@dataclass(frozen=True)
class PortScore:
    pair: tuple[int, int]
    value: float  # best linear worst gain error over the starts, after the descents
    estimate: float  # the linear engine's error estimate (predicted contact opening) at that point
    proxy: float  # value + max(0, estimate - LINEAR_TRUST): the ranking key
    stiffness: tuple[float, ...]  # the point the value was reached at

    def to_dict(self) -> dict:
        return {"pair": list(self.pair), "proxy": round(self.proxy, 6), "value": round(self.value, 6),
                "estimate": round(self.estimate, 6)}


def symmetric_inputs(objectives, phase: float) -> bool:
    """Whether swapping input1 and input2 leaves every objective's score unchanged: each gate's
    cases 01 and 10 have one target, and the input phase is 0 or pi (a swap conjugates it)."""
    gates = all(GATES[o.gate][1] == GATES[o.gate][2] for o in objectives)
    return gates and abs(math.sin(phase)) < 1e-12


def candidate_pairs(material: Material, symmetric: bool) -> list[tuple[int, int]]:
    """Every (input1, input2) of distinct particles other than the source and the output, ascending;
    with ``symmetric`` one of each unordered pair (input1 < input2)."""
    free = [i for i in range(material.n) if i not in (material.source_index, material.output_index)]
    pairs = itertools.combinations(free, 2) if symmetric else itertools.permutations(free, 2)
    return [tuple(p) for p in pairs]


def same_pair(a, b, symmetric: bool) -> bool:
    return tuple(a) == tuple(b) or (symmetric and tuple(a) == tuple(b)[::-1])


def screen_starts(k: np.ndarray, starts: int, seed) -> np.ndarray:
    """``[starts, n]``: ``k`` and ``starts - 1`` uniform random stiffness sets drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    return np.vstack([np.asarray(k, float)[None]] + [rng.uniform(K_MIN, K_MAX, size=(1, len(k)))
                                                     for _ in range(starts - 1)])


def score_pair(material: Material, model: Model, objectives, pair, starts: np.ndarray, steps: int,
               linear_engine=None) -> tuple[PortScore, int]:
    """One pair's :class:`PortScore` from the start points ``[s, n]``; and the linear evaluations made."""
    from granwork.design.multistart import descend
    from granwork.design.polish import _Problem, _split_equal_neighbours
    from granwork.evaluation import evaluate
    m = material.with_(input1=int(pair[0]), input2=int(pair[1]))
    p = _Problem(m, model, objectives, None, linear_engine)
    n = m.n
    zero = np.zeros((1, n))
    off = np.zeros_like(p.targets)
    box = np.full(n, K_MIN), np.full(n, K_MAX)
    best_k, best_v = None, math.inf
    for j, k0 in enumerate(starts):
        k0 = _split_equal_neighbours(p, k0.copy()) if j == 0 else k0
        k, v = descend(p, k0, zero, off, *box, steps)
        if v < best_v:
            best_k, best_v = k, v
    ev = evaluate(p.at(best_k), model, p.omegas, p.linear)
    est = max(ev.error_estimate.values()) if ev.ok and ev.error_estimate else math.inf
    proxy = best_v + max(0.0, est - LINEAR_TRUST)
    return PortScore((int(pair[0]), int(pair[1])), float(best_v), float(est), float(proxy),
                     tuple(float(v) for v in best_k)), p.linear_runs + 1


def screen(material: Material, model: Model, objectives, pairs=None, steps: int = SCREEN_STEPS,
           starts: int = 1, seed=0, linear_engine=None) -> tuple[list[PortScore], dict]:
    """The candidate pairs (default: :func:`candidate_pairs`) ranked by their proxy, best first
    (module docstring); and ``{"pairs", "linear_runs", "seconds"}`` of the screen."""
    from granwork.linear.engine import LinearEngine
    if not isinstance(steps, int) or steps < 1:
        raise InputError("steps", f"must be an integer >= 1, got {steps!r}")
    if not isinstance(starts, int) or starts < 1:
        raise InputError("starts", f"must be an integer >= 1, got {starts!r}")
    t0 = time.perf_counter()
    engine = linear_engine or LinearEngine()
    if pairs is None:
        pairs = candidate_pairs(material, symmetric_inputs(objectives, _phase(material, model)))
    ks = screen_starts(material.k, starts, seed)
    rows, runs = [], 0
    for pair in pairs:
        row, r = score_pair(material, model, objectives, pair, ks, steps, engine)
        rows.append(row)
        runs += r
    rows.sort(key=lambda r: (r.proxy, r.pair))
    return rows, {"pairs": len(rows), "linear_runs": runs, "seconds": round(time.perf_counter() - t0, 3)}


def _phase(material: Material, model: Model) -> float:
    return material.phase if material.phase is not None else model.phase


def polish_ports(material: Material, model: Model, objectives, ports: int, seed: int = 0,
                 max_seconds: float = 120.0, screen_steps: int = SCREEN_STEPS, screen_starts: int = 1,
                 pairs=None, log=None, linear_engine=None, **multistart):
    """The MD-checked multistart polish (granwork.design.multistart.polish_multistart) at ``ports``
    input pairs: the material's own pair, then the ``ports - 1`` best others of :func:`screen`
    (seeded by ``seed``); the best by MD (published F, then the unrounded worst error) wins.

    ``max_seconds`` bounds the whole: the screen's time counts, and each polish gets the time left
    over the polishes left (one that stops early passes its time on); every polish has the same
    ``seed`` and ``multistart`` options. ``pairs``: the candidates screened (default every pair
    of :func:`candidate_pairs`; the material's own is dropped from them). Returns the winner's result with ``before`` the material's
    own (MD at its ports), ``seconds``, ``md_runs`` and ``linear_runs`` of the whole, and ``ports``:
    ``{"screen": [PortScore.to_dict, ...], "screen_seconds", "polished": [per pair: pair, md_F,
    md_minimax, seconds], "winner": [input1, input2]}``.
    """
    from granwork.design.multistart import polish_multistart
    from granwork.linear.engine import LinearEngine
    if not isinstance(ports, int) or isinstance(ports, bool) or ports < 1:
        raise InputError("ports", f"must be an integer >= 1, got {ports!r}")
    t0 = time.perf_counter()
    engine = linear_engine or LinearEngine()
    own = (material.input1, material.input2)
    sym = symmetric_inputs(objectives, _phase(material, model))
    rows, info = [], {"pairs": 0, "linear_runs": 0, "seconds": 0.0}
    chosen = [own]
    if ports > 1:
        pairs = [tuple(p) for p in (candidate_pairs(material, sym) if pairs is None else pairs)
                 if not same_pair(p, own, sym)]
        rows, info = screen(material, model, objectives, pairs, screen_steps, screen_starts, seed, engine)
        chosen += [r.pair for r in rows[:ports - 1]]
    results, polished = [], []
    for j, pair in enumerate(chosen):
        left = max_seconds - (time.perf_counter() - t0)
        if j and left <= 0:
            break
        m = material.with_(input1=pair[0], input2=pair[1])
        res = polish_multistart(m, model, objectives, seed=seed, max_seconds=max(left, 1.0) / (len(chosen) - j),
                                linear_engine=engine, log=log, **multistart)
        results.append(res)
        polished.append({"pair": list(pair), "md_F": res.after["md"].key[0], "md_minimax": res.after["md"].key[1],
                         "seconds": round(res.seconds, 3)})
        if log:
            log({"kind": "ports", **polished[-1]})
    win = min(range(len(results)), key=lambda i: (*results[i].after["md"].key, i))
    best = results[win]
    best.before = results[0].before
    best.start = material
    best.md_runs = sum(r.md_runs for r in results)
    best.linear_runs = sum(r.linear_runs for r in results) + info["linear_runs"]
    best.seconds = time.perf_counter() - t0
    best.ports = {"screen": [r.to_dict() for r in rows], "screen_seconds": info["seconds"], "polished": polished,
                  "winner": list(chosen[win])}
    return best
