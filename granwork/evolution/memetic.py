"""Memetic AFPO: selected members polished with the linear gradient during evolution.

An experiment's optional ``[polish]`` table::

    [polish]
    every = 10          # polish in every generation that is a multiple of this (1 = every one)
    which = "clades"    # clades: the best member of each of the `count` best clades; best: the `count` best
    count = 2
    iterations = 100    # trust-region SLP iterations per polish (granwork.design.multistart.descend)
    hops = 0            # perturbed restarts per polish (drawn from a stream of the seed, generation and id)
    grid = 0.1          # the polished genome written back on this stiffness grid (linear grid search);
                        # 0: written back continuous
    final = 0           # in the last generation, also the `final` best members (by `which`) polished
    final_seconds = 120 #   by the MD-checked multistart polish (granwork.design.multistart), this many
    final_starts = 4    #   seconds at most each, from the member and final_starts - 1 random stiffness
    final_hops = 200    #   sets, then final_hops perturbed restarts of the best

"Best" is the worst objective on unrounded gains (then the id). Each chosen member's polished
genome joins that generation's candidates as its child (same clade and age, so selection treats it
as an offspring), scored by the experiment's engine like any new genome; the polish is linear-only,
its gains offset by the member's recorded gains minus the linear ones when the member was scored
by MD. Its linear evaluations (a gain or a gain-and-Jacobian evaluation counts one) are counted in
``counters["polish_evaluations"]`` (journal, checkpoint, run.h5 ``/observables/polish_evaluations``),
beside ``evaluations``, which counts the engine evaluations of the polished genomes too. The polish
draws nothing from the run's generator, so a memetic run stays reproducible across resumes.

``final``: the linear polish above trusts the linear model between MD checks; where contacts open
it improves the linear gate more than the MD one (polycomputation at omega 20). The last
generation's final polish is the one of ``granwork polish --starts``: every descent kept only when
MD confirms it, at the run's model and fidelity. Its MD runs are counted in
``counters["polish_md_evaluations"]`` and its linear ones in ``polish_evaluations``; the polished
members join the last generation as children and, with ``engine = "auto"``, are scored by MD
before selection. Its draws come from a stream of the seed and the member's id; a polish that
reaches its time bound ``final_seconds`` before its ``final_hops`` restarts are done is the one
part of a run whose result depends on the machine's speed (evolve.log says when it did).
"""
from __future__ import annotations

import numpy as np

from granwork.errors import InputError

WHICH = ("clades", "best")
DEFAULTS = {"every": 10, "which": "clades", "count": 2, "iterations": 100, "hops": 0, "grid": 0.1,
            "final": 0, "final_seconds": 120.0, "final_starts": 4, "final_hops": 200}


def check_table(table: dict, where: str = "") -> dict:
    """The ``[polish]`` table checked (unknown keys, types, ranges); defaults not filled in."""
    if not isinstance(table, dict):
        raise InputError(f"{where}polish", "must be a table")
    extra = sorted(set(table) - set(DEFAULTS))
    if extra:
        raise InputError(f"{where}polish.{extra[0]}", f"unknown key (allowed: {', '.join(sorted(DEFAULTS))})")
    out = {}
    for key in ("every", "count", "iterations", "hops", "final", "final_starts", "final_hops"):
        if key in table:
            v = table[key]
            lo = 0 if key in ("hops", "final", "final_hops") else 1
            if not isinstance(v, int) or isinstance(v, bool) or v < lo:
                raise InputError(f"{where}polish.{key}", f"must be an integer >= {lo}, got {v!r}")
            out[key] = v
    if "which" in table:
        if table["which"] not in WHICH:
            raise InputError(f"{where}polish.which", f"must be one of {', '.join(WHICH)}, got {table['which']!r}")
        out["which"] = table["which"]
    if "grid" in table:
        v = table["grid"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v == 0 or 1e-3 <= v <= 9):
            raise InputError(f"{where}polish.grid", f"must be 0 (continuous) or a step in [0.001, 9], got {v!r}")
        out["grid"] = float(v)
    if "final_seconds" in table:
        v = table["final_seconds"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 1 <= v <= 86400:
            raise InputError(f"{where}polish.final_seconds", f"must be a number of seconds in [1, 86400], got {v!r}")
        out["final_seconds"] = float(v)
    return out


def settings(table: dict) -> dict:
    return DEFAULTS | table


def choose(population, count: int, which: str) -> list:
    """The members to polish, best first: ``which`` = best (the ``count`` best) or clades (the best
    member of each of the ``count`` best clades); best = lowest worst unrounded objective (the
    rounded one where selection keeps no unrounded scores), then id."""
    ranked = sorted(population, key=lambda i: (float(np.max(i.raw if i.raw is not None else i.objectives)), i.id))
    if which == "best":
        return ranked[:count]
    out, clades = [], set()
    for ind in ranked:
        if ind.clade not in clades:
            clades.add(ind.clade)
            out.append(ind)
            if len(out) == count:
                break
    return out


def _offset(ind, objectives, model, linear_gains) -> np.ndarray | None:
    """Recorded (MD) gains minus linear gains ``[k, 4]`` of a member not scored by the linear engine."""
    r = ind.result
    if r["status"] != "ok" or r["engine"] == "linear":
        return None
    rec = np.stack([np.asarray(r["gains"][o.drive(ind.material.omega, model.omega)], float) for o in objectives])
    return rec - linear_gains


def polished_children(evo) -> list:
    """The polished children of this generation (none unless it is a polish generation)."""
    table = evo.exp.polish
    if not table:
        return []
    cfg = settings(table)
    if evo.generation % cfg["every"]:
        return []
    from granwork.design.multistart import polish_linear
    from granwork.design.polish import _Problem
    from granwork.evolution.afpo import genome_key
    from granwork.linear.engine import LinearEngine
    engine = getattr(evo, "_polish_engine", None) or LinearEngine()
    evo._polish_engine = engine
    children, seen = [], {genome_key(i.material) for i in evo.population}
    for ind in choose(evo.population, cfg["count"], cfg["which"]):
        offset = None
        if ind.result["engine"] != "linear" and ind.result["status"] == "ok":
            p = _Problem(ind.material, evo.model, evo.objectives, None, engine)
            offset = _offset(ind, evo.objectives, evo.model, p.linear_gains(ind.material.k, False)[0])
        rng = np.random.default_rng([evo.exp.seed, evo.generation, ind.id])
        m, evals, _ = polish_linear(ind.material, evo.model, evo.objectives, offset, cfg["iterations"],
                                    cfg["grid"] or None, cfg["hops"], rng, linear_engine=engine)
        evo.counters["polish_evaluations"] = evo.counters.get("polish_evaluations", 0) + evals
        key = genome_key(m)
        if key not in seen:  # a fixed point (or a twin) adds nothing
            seen.add(key)
            children.append(evo._new(ind, m, ind.age))
    return children


def final_children(evo) -> list:
    """The last generation's MD-checked polished children (none unless ``[polish] final`` > 0)."""
    table = evo.exp.polish
    if not table or evo.generation != evo.exp.generations:
        return []
    cfg = settings(table)
    if not cfg["final"]:
        return []
    from granwork.design.multistart import STOP, polish_multistart
    from granwork.evolution.afpo import genome_key
    children, seen = [], {genome_key(i.material) for i in evo.population}
    for ind in choose(evo.population, cfg["final"], cfg["which"]):
        res = polish_multistart(ind.material, evo.model, evo.objectives, starts=cfg["final_starts"],
                                hops=cfg["final_hops"], seed=[evo.exp.seed, evo.generation, ind.id],
                                max_seconds=cfg["final_seconds"])
        # the search stops at its stop value, after all its descents, or at the time bound
        timed_out = len(res.trace) < cfg["final_starts"] + cfg["final_hops"] and res.trace[-1]["best"] >= STOP
        evo.folder.log(f"final polish of {ind.id}: MD F {res.before['md'].key[0]:.2f} -> {res.after['md'].key[0]:.2f}"
                       f" in {res.seconds:.0f} s ({res.md_runs} MD, {res.linear_runs} linear runs)"
                       + (": stopped by final_seconds" if timed_out else ""))
        evo.counters["polish_evaluations"] = evo.counters.get("polish_evaluations", 0) + res.linear_runs
        evo.counters["polish_md_evaluations"] = evo.counters.get("polish_md_evaluations", 0) + res.md_runs
        key = genome_key(res.material)
        if key not in seen:
            seen.add(key)
            children.append(evo._new(ind, res.material, ind.age))
    return children
