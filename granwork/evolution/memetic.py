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
    ports = 1           # each polish also tries ports - 1 other input pairs (below)
    final_ports = 1     # the final polish at the member's pair and the final_ports - 1 best of a screen
    guard = false       # the linear polishes penalise predicted contact opening (below)
    search = 0          # in the last generation, a guarded port search at the best member's pair and
    search_hops = 80    #   the `search` best pairs of a full screen, search_hops perturbed restarts
    search_seconds = 300 #  each, within search_seconds (screen included; below)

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

``ports`` (Lamarckian port moves): the polish decides what stiffnesses can reach at the member's
input ports, and the ports decide what a polish can reach. With ``ports = K > 1`` each chosen
member's polish also runs at K - 1 other input pairs: PORT_DRAWS (K - 1) candidate pairs drawn at
random (never the source, the output or the member's own pair; unordered for input-symmetric
gates), ranked by the linear screen of granwork.design.ports from the member's stiffnesses, the
K - 1 best polished as the member's own pair is (same iterations and hops; no MD offset, which
belongs to the member's pair). The genome written back is the best of the K by the linear
engine's error estimate first (a result whose predicted contact opening exceeds LINEAR_TRUST
comes after every one that does not: there the linear gains are not MD's) and then its polished
worst error; it carries its ports. The pairs and the other pairs' hops draw from a stream of the
seed, generation, id and 1, so ``ports = 1`` draws exactly as before. The screen's, the polishes'
and the estimates' linear evaluations are all counted in ``polish_evaluations``.
``final_ports``: the final polish is granwork.design.ports.polish_ports (the member's pair and the
``final_ports - 1`` best pairs of the full screen, MD picks), in the same ``final_seconds``.

``guard``: every linear polish above (the member's and the port moves') accepts its steps on the
worst error plus the predicted contact opening beyond LINEAR_TRUST
(granwork.design.multistart.opening_penalty), so it stays where the linear gains are MD's. Unguarded,
a linear search with restarts ends where contacts open (polycomputation, ports (28, 29), a random
start: linear F 0.06 at an estimate of 1.8); guarded, 150 hops of 300 iterations reached linear
0.011 at an estimate of 0.014, MD F 0.02, in 21 s without one MD run (README, issue 10).

``search = P`` (port search): in the last generation the best member (by ``which``) is screened at
every candidate pair (granwork.design.ports.screen, from its stiffnesses), and the guarded linear
polish (``iterations`` SLP steps, ``search_hops`` restarts) runs at its own pair and then at the P
best of the screen, best first, until ``search_seconds`` (screen included) is spent: how many pairs
are polished is the one part of such a run that depends on the machine's speed (evolve.log says).
Every result joins the last generation as a child of the member, scored by the run's engine (under
``auto`` MD confirms the final front, so MD checks the winners only). Its draws come from a stream
of the seed, generation, id and 2; its linear evaluations count in ``polish_evaluations``.
"""
from __future__ import annotations

import numpy as np

from granwork.errors import InputError

WHICH = ("clades", "best")
DEFAULTS = {"every": 10, "which": "clades", "count": 2, "iterations": 100, "hops": 0, "grid": 0.1,
            "final": 0, "final_seconds": 120.0, "final_starts": 4, "final_hops": 200, "ports": 1, "final_ports": 1,
            "guard": False, "search": 0, "search_hops": 80, "search_seconds": 300.0}
PORT_DRAWS = 3  # candidate pairs screened per extra pair polished


def check_table(table: dict, where: str = "") -> dict:
    """The ``[polish]`` table checked (unknown keys, types, ranges); defaults not filled in."""
    if not isinstance(table, dict):
        raise InputError(f"{where}polish", "must be a table")
    extra = sorted(set(table) - set(DEFAULTS))
    if extra:
        raise InputError(f"{where}polish.{extra[0]}", f"unknown key (allowed: {', '.join(sorted(DEFAULTS))})")
    out = {}
    for key in ("every", "count", "iterations", "hops", "final", "final_starts", "final_hops", "ports", "final_ports",
                "search", "search_hops"):
        if key in table:
            v = table[key]
            lo = 0 if key in ("hops", "final", "final_hops", "search", "search_hops") else 1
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
    for key in ("final_seconds", "search_seconds"):
        if key in table:
            v = table[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 1 <= v <= 86400:
                raise InputError(f"{where}polish.{key}", f"must be a number of seconds in [1, 86400], got {v!r}")
            out[key] = float(v)
    if "guard" in table:
        if not isinstance(table["guard"], bool):
            raise InputError(f"{where}polish.guard", f"must be true or false, got {table['guard']!r}")
        out["guard"] = table["guard"]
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


def _engine(evo):
    """The run's polish engine: one LinearEngine kept on the run (its caches serve every polish)."""
    engine = getattr(evo, "_polish_engine", None)
    if engine is None:
        from granwork.linear.engine import LinearEngine
        engine = evo._polish_engine = LinearEngine()
    return engine


def _last_generation(evo, key: str) -> dict | None:
    """The ``[polish]`` settings if this is the run's last generation and ``key`` is on, else None."""
    table = evo.exp.polish
    if not table or evo.generation != evo.exp.generations:
        return None
    cfg = settings(table)
    return cfg if cfg[key] else None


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
    engine = _engine(evo)
    children, seen = [], {genome_key(i.material) for i in evo.population}
    for ind in choose(evo.population, cfg["count"], cfg["which"]):
        offset = None
        if ind.result["engine"] != "linear" and ind.result["status"] == "ok":
            p = _Problem(ind.material, evo.model, evo.objectives, None, engine)
            offset = _offset(ind, evo.objectives, evo.model, p.linear_gains(ind.material.k, False)[0])
        rng = np.random.default_rng([evo.exp.seed, evo.generation, ind.id])
        m, evals, v = polish_linear(ind.material, evo.model, evo.objectives, offset, cfg["iterations"],
                                    cfg["grid"] or None, cfg["hops"], rng, linear_engine=engine, guard=cfg["guard"])
        if cfg["ports"] > 1:
            m, more = _port_moves(evo, ind, m, v, cfg, engine)
            evals += more
        evo.counters["polish_evaluations"] = evo.counters.get("polish_evaluations", 0) + evals
        key = genome_key(m)
        if key not in seen:  # a fixed point (or a twin) adds nothing
            seen.add(key)
            children.append(evo._new(ind, m, ind.age))
    return children


def _trusted_key(m, v: float, model, objectives, engine) -> tuple:
    """(predicted contact opening beyond LINEAR_TRUST, polished worst error): the ranking of port moves."""
    from granwork.measure.errors import LINEAR_TRUST
    from granwork.evaluation import evaluate
    omegas = list(dict.fromkeys(o.drive(m.omega, model.omega) for o in objectives))
    ev = evaluate(m, model, omegas, engine)
    est = max(ev.error_estimate.values()) if ev.ok and ev.error_estimate else np.inf
    return (bool(est > LINEAR_TRUST), v)


def _port_moves(evo, ind, m_own, v_own: float, cfg: dict, engine):
    """The member's polished genome ``m_own`` (worst error ``v_own``) against ``ports - 1`` other
    input pairs polished the same way (module docstring): (the best genome, linear evaluations)."""
    from granwork.design import ports as P
    from granwork.design.multistart import polish_linear
    mat = ind.material
    sym = P.symmetric_inputs(evo.objectives, mat.phase if mat.phase is not None else evo.model.phase)
    own = (mat.input1, mat.input2)
    pool = [p for p in P.candidate_pairs(mat, sym) if not P.same_pair(p, own, sym)]
    rng = np.random.default_rng([evo.exp.seed, evo.generation, ind.id, 1])
    extra = cfg["ports"] - 1
    draws = [pool[i] for i in sorted(rng.choice(len(pool), size=min(len(pool), PORT_DRAWS * extra), replace=False))]
    rows, info = P.screen(mat, evo.model, evo.objectives, draws, linear_engine=engine)
    evals = info["linear_runs"] + 1
    best_key, best = _trusted_key(m_own, v_own, evo.model, evo.objectives, engine), m_own
    for row in rows[:extra]:
        start = mat.with_(input1=row.pair[0], input2=row.pair[1])
        m, e, v = polish_linear(start, evo.model, evo.objectives, None, cfg["iterations"], cfg["grid"] or None,
                                cfg["hops"], rng, linear_engine=engine, guard=cfg["guard"])
        key = _trusted_key(m, v, evo.model, evo.objectives, engine)
        evals += e + 1
        if key < best_key:
            best_key, best = key, m
    return best, evals


def final_children(evo) -> list:
    """The last generation's MD-checked polished children (none unless ``[polish] final`` > 0)."""
    cfg = _last_generation(evo, "final")
    if cfg is None:
        return []
    from granwork.design.multistart import STOP, polish_multistart
    from granwork.evolution.afpo import genome_key
    children, seen = [], {genome_key(i.material) for i in evo.population}
    for ind in choose(evo.population, cfg["final"], cfg["which"]):
        kw = dict(starts=cfg["final_starts"], hops=cfg["final_hops"], seed=[evo.exp.seed, evo.generation, ind.id],
                  max_seconds=cfg["final_seconds"])
        if cfg["final_ports"] > 1:
            from granwork.design.ports import polish_ports
            res = polish_ports(ind.material, evo.model, evo.objectives, cfg["final_ports"], **kw)
            evo.folder.log(f"final polish of {ind.id}: ports {res.ports['polished']}, winner {res.ports['winner']}")
        else:
            res = polish_multistart(ind.material, evo.model, evo.objectives, **kw)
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


def search_children(evo) -> list:
    """The last generation's port-search children (none unless ``[polish] search`` > 0; module docstring)."""
    cfg = _last_generation(evo, "search")
    if cfg is None:
        return []
    import time
    from granwork.design import ports as P
    from granwork.design.multistart import polish_linear
    from granwork.evolution.afpo import genome_key
    t0 = time.perf_counter()
    engine = _engine(evo)
    ind = choose(evo.population, 1, cfg["which"])[0]
    mat = ind.material
    sym = P.symmetric_inputs(evo.objectives, mat.phase if mat.phase is not None else evo.model.phase)
    own = (mat.input1, mat.input2)
    pool = [p for p in P.candidate_pairs(mat, sym) if not P.same_pair(p, own, sym)]
    rows, info = P.screen(mat, evo.model, evo.objectives, pool, linear_engine=engine)
    evals = info["linear_runs"]
    rng = np.random.default_rng([evo.exp.seed, evo.generation, ind.id, 2])
    children, seen, done = [], {genome_key(i.material) for i in evo.population}, []
    for pair in [own] + [r.pair for r in rows[:cfg["search"]]]:
        if done and time.perf_counter() - t0 > cfg["search_seconds"]:
            break
        start = mat.with_(input1=pair[0], input2=pair[1])
        m, e, v = polish_linear(start, evo.model, evo.objectives, None, cfg["iterations"], None,
                                cfg["search_hops"], rng, linear_engine=engine, guard=True)
        evals += e
        done.append(f"{pair[0]},{pair[1]}:{v:.3f}")
        key = genome_key(m)
        if key not in seen:
            seen.add(key)
            children.append(evo._new(ind, m, ind.age))
    evo.counters["polish_evaluations"] = evo.counters.get("polish_evaluations", 0) + evals
    evo.folder.log(f"port search of {ind.id}: screen {info['seconds']:.0f} s, {len(done)} of {cfg['search'] + 1}"
                   f" pairs polished in {time.perf_counter() - t0:.0f} s (pair:guarded value) {' '.join(done)}")
    return children
