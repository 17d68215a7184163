"""Age-fitness Pareto optimisation (Schmidt and Lipson, GECCO 2010): genome, operators, selection.

Pure functions over plain values; the only randomness is the ``numpy.random.Generator`` passed in.

Genome (REFERENCE.md): one stiffness per disk on a 0.1 grid in [1, 10] and the two input
indices (distinct, never the source or the output). Optional genes (the paper's Fig. 3): the
drive frequency ``omega`` (0.1 grid in ``omega_range``), the phase of input 2 against input 1
(0.01 rad grid in [0, 2 pi)) and the output position.

Mutation: with probability ``p_stiffness`` (0.75) one random disk's stiffness gets Gaussian noise
(sigma 0.1), is rounded to the grid and clipped to [1, 10], redrawn until it changes; otherwise one
of the other genes, chosen uniformly (input1, input2 and whichever of output, omega, phase are
evolved), changes: a port moves to a random allowed index other than its own, omega and phase get
Gaussian noise on their grid, redrawn until they change. Without extras this is the published
operator (inputs 50/50). A mutated genome always differs from its parent.

Selection (one generation, ``select``): every candidate has the minimised vector
(age, objective_1, ..., objective_k). ``a`` dominates ``b`` when a <= b in every component and
a < b in one, or when the vectors are equal and ``a`` has the lower id (so of identical twins,
e.g. a duplicated genome of the same age, the one created first wins; every tie is broken).
Candidates are sorted into fronts by this relation (front 0 non-dominated, front 1 non-dominated
once front 0 is removed, ...). Whole fronts are kept in order while they fit in the population;
the first front that does not fit is cut by crowding distance (NSGA-II, on the vector normalised
by the front's range, the extremes infinite), larger distances kept first, ties by lower id.
So the most dominated individuals are removed first and the population comes back to its size.

Fill (``select(..., fill=...)``): ``"fronts"`` (default) is the rule above. Every lineage inherits
its founder's age, so the (age, objectives) fronts hold one member of each age layer apiece and
the layers share the population about equally, however much better the best lineage is (in a
published-size single-NAND run, about 10 layers of 5 each). ``"objectives"`` keeps the
non-dominated front on (age, objectives) whole (AFPO's protection of young lineages, the
newcomer included) and fills the remaining places by non-dominated sorting on the objectives
alone (the same tie rules, the last front cut by crowding), so the places go to the fittest.

Tie-breaking values (``select(..., tiebreak=...)``, optional): when two candidates' vectors are equal,
the one whose tie-breaking vector Pareto-dominates the other's wins before the id decides. The
evolution passes the unrounded objectives here (experiment ``[selection] fitness = "tiebreak"``), so
of two materials with the same age and the same published rounded F the one nearer the gate wins.
"""
from __future__ import annotations

import bisect
import json
import math
from dataclasses import dataclass

import numpy as np

from granwork.system.geometry import Lattice
from granwork.system.material import K_MAX, K_MIN, Material

K_DECIMALS = 1
OMEGA_DECIMALS = 1
PHASE_DECIMALS = 2
TWO_PI = 2 * math.pi


@dataclass(frozen=True)
class GenomeSpace:
    """What evolves and where: the lattice, fixed ports and the optional genes."""
    rows: int = 5
    cols: int = 6
    source: int | None = None  # None: the lattice default
    output: int | None = None  # the fixed output (None: lattice default); the start when evolved
    evolve_output: bool = False
    evolve_omega: bool = False
    omega_range: tuple[float, float] = (1.0, 54.0)
    omega_sigma: float = 1.0
    evolve_phase: bool = False
    phase_sigma: float = math.pi / 8
    k_sigma: float = 0.1
    p_stiffness: float = 0.75

    @property
    def lattice(self) -> Lattice:
        return Lattice(self.rows, self.cols)

    @property
    def source_index(self) -> int:
        return self.lattice.default_source if self.source is None else self.source

    @property
    def fixed_output(self) -> int:
        return self.lattice.default_output if self.output is None else self.output

    def other_genes(self) -> list[str]:
        genes = ["input1", "input2"]
        if self.evolve_output:
            genes.append("output")
        if self.evolve_omega:
            genes.append("omega")
        if self.evolve_phase:
            genes.append("phase")
        return genes


def _grid(v: float, decimals: int) -> float:
    return float(round(float(v), decimals))


def _make(space: GenomeSpace, k, in1: int, in2: int, output: int | None, omega, phase) -> Material:
    return Material(tuple(map(float, k)), int(in1), int(in2), space.rows, space.cols,
                    space.source, output if space.evolve_output else space.output,
                    omega if space.evolve_omega else None, phase if space.evolve_phase else None)


def random_genome(space: GenomeSpace, rng: np.random.Generator) -> Material:
    """Stiffnesses uniform in [1, 10] rounded to 0.1; ports uniform among the allowed indices."""
    n = space.lattice.n
    k = [_grid(v, K_DECIMALS) for v in rng.uniform(K_MIN, K_MAX, n)]
    src = space.source_index
    if space.evolve_output:
        out = int(rng.choice([i for i in range(n) if i != src]))
    else:
        out = space.fixed_output
    allowed = [i for i in range(n) if i not in (src, out)]
    in1, in2 = (int(v) for v in rng.choice(allowed, size=2, replace=False))
    omega = phase = None
    if space.evolve_omega:
        lo, hi = space.omega_range
        omega = _grid(rng.uniform(lo, hi), OMEGA_DECIMALS)
    if space.evolve_phase:
        phase = _grid(rng.uniform(0.0, TWO_PI), PHASE_DECIMALS) % _grid(TWO_PI, PHASE_DECIMALS)
    return _make(space, k, in1, in2, out, omega, phase)


def _mutate_stiffness(k: list[float], space: GenomeSpace, rng: np.random.Generator) -> None:
    i = int(rng.integers(len(k)))
    while True:
        v = min(K_MAX, max(K_MIN, _grid(k[i] + rng.normal(0.0, space.k_sigma), K_DECIMALS)))
        if v != k[i]:
            k[i] = v
            return


def mutate(m: Material, space: GenomeSpace, rng: np.random.Generator) -> Material:
    """A copy of ``m`` with one gene changed (see the module docstring); never equal to ``m``."""
    k = list(m.stiffness)
    # the output (a Lattice is made to find the default) only where it is used
    in1, in2, omega, phase = m.input1, m.input2, m.omega, m.phase
    out = m.output_index if space.evolve_output else None
    n = len(k)
    if rng.random() < space.p_stiffness:
        _mutate_stiffness(k, space, rng)
    else:
        genes = space.other_genes()
        gene = genes[int(rng.integers(len(genes)))]
        if gene in ("input1", "input2", "output"):
            out = m.output_index
            current = {"input1": in1, "input2": in2, "output": out}[gene]
            taken = {space.source_index, in1, in2, out}
            allowed = [i for i in range(n) if i not in taken]
            if not allowed:  # a lattice too small to move the port: change a stiffness instead
                _mutate_stiffness(k, space, rng)
            else:
                # rng.choice(allowed) draws exactly this (the same stream), without making an array
                new = allowed[int(rng.integers(0, len(allowed)))]
                assert new != current
                if gene == "input1":
                    in1 = new
                elif gene == "input2":
                    in2 = new
                else:
                    out = new
        elif gene == "omega":
            lo, hi = space.omega_range
            while True:
                w = min(hi, max(lo, _grid(omega + rng.normal(0.0, space.omega_sigma), OMEGA_DECIMALS)))
                if w != omega:
                    omega = w
                    break
        else:  # phase, wrapped onto [0, 2 pi)
            top = _grid(TWO_PI, PHASE_DECIMALS)
            while True:
                p = _grid((phase + rng.normal(0.0, space.phase_sigma)) % TWO_PI, PHASE_DECIMALS) % top
                p = _grid(p, PHASE_DECIMALS)
                if p != phase:
                    phase = p
                    break
    # every branch above changes its gene (tests/test_afpo.py checks that a mutation changes one)
    return _make(space, k, in1, in2, out, omega, phase)


_KEY_ENCODER = json.JSONEncoder(sort_keys=True, separators=(",", ":"))  # made once: see runstore.dumps


def genome_key(m: Material) -> str:
    """Canonical text of a genome: the cache key (equal genomes, equal keys)."""
    return _KEY_ENCODER.encode(m.to_dict() | {"rows": m.rows, "cols": m.cols})


# --- selection -------------------------------------------------------------------------------

def _pareto_less(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.all(a <= b) and np.any(a < b))


def dominates(a: np.ndarray, b: np.ndarray, id_a: int, id_b: int, tie_a=None, tie_b=None) -> bool:
    """The selection's dominance on minimised vectors; equal vectors are decided by the
    tie-breaking vectors (when given and one Pareto-dominates the other), then by the lower id."""
    if _pareto_less(a, b):
        return True
    if not np.array_equal(a, b):
        return False
    if tie_a is not None and tie_b is not None:
        if _pareto_less(tie_a, tie_b):
            return True
        if _pareto_less(tie_b, tie_a):
            return False
    return bool(id_a < id_b)


# Dominance matrices of up to this many distinct vectors are kept (36 MB of booleans); above it
# their rows are recomputed when needed, so memory stays O(block x classes) however big the pool.
_STORE_MAX_CLASSES = 6000
_BLOCK = 512


def _classes(vectors: np.ndarray):
    """Distinct rows in lexicographic order (a linear extension of Pareto dominance: a row that
    dominates another comes first), and the class of every row.

    vectors ``[p, d]`` -> (distinct ``[u, d]``, class ``[p]`` int).
    """
    p = len(vectors)
    order = np.lexsort(vectors.T[::-1]) if vectors.shape[1] else np.arange(p)
    w = vectors[order]
    new = np.ones(p, dtype=bool)
    if p > 1:
        new[1:] = np.any(w[1:] != w[:-1], axis=1)
    cls = np.empty(p, dtype=np.intp)
    cls[order] = np.cumsum(new) - 1
    return w[new], cls


def _dominance_rows(w: np.ndarray, rows: np.ndarray) -> tuple[int, np.ndarray]:
    """Which distinct vectors each of ``rows`` (sorted indices into ``w [u, d]``) Pareto-dominates:
    (lo, ``[len(rows), u - lo]`` bool over the columns ``lo:``). Distinct vectors make a <= b
    everywhere strict somewhere, and lexicographic order puts the dominated after ``lo = rows[0]``."""
    lo = int(rows[0])
    a, b = w[rows], w[lo:]
    out = a[:, None, 0] <= b[None, :, 0]
    for c in range(1, w.shape[1]):
        out &= a[:, None, c] <= b[None, :, c]
    out[np.arange(len(rows)), rows - lo] = False
    return lo, out


def _class_layers(w: np.ndarray, height: np.ndarray) -> np.ndarray:
    """First front of every class ``[u]`` when class c occupies ``height[c] + 1`` consecutive
    fronts: the longest path to it through Pareto dominance, each class weighted by its height.

    Event order: a class starts at the front where its last dominating class has finished, so
    the loop runs once per distinct finishing front, each pass one block of dominance rows.
    """
    u = len(w)
    store = u <= _STORE_MAX_CLASSES
    full = np.zeros((u, u), dtype=bool) if store else None
    count = np.zeros(u, dtype=np.int64)  # classes dominating each class, not yet finished
    for a in range(0, u, _BLOCK):
        lo, blk = _dominance_rows(w, np.arange(a, min(u, a + _BLOCK)))
        count[lo:] += blk.sum(axis=0)
        if store:
            full[a:a + len(blk), lo:] = blk
    start = np.full(u, -1, dtype=np.int64)
    start[count == 0] = 0
    finish = np.where(start >= 0, height + 1, np.iinfo(np.int64).max)
    done = np.zeros(u, dtype=bool)
    while True:
        live = (start >= 0) & ~done
        if not live.any():
            break
        t = finish[live].min()
        now = np.flatnonzero(live & (finish == t))
        done[now] = True
        if store:
            count -= full[now].sum(axis=0)
        else:
            for a in range(0, len(now), _BLOCK):
                lo, blk = _dominance_rows(w, now[a:a + _BLOCK])
                count[lo:] -= blk.sum(axis=0)
        fresh = np.flatnonzero((count == 0) & (start < 0))
        start[fresh] = t
        finish[fresh] = t + height[fresh] + 1
    return start


def _pareto_less_pairs(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Row-wise ``x < y`` in the Pareto sense, ``[m, e]`` x2 -> ``[m]`` bool."""
    return np.all(x <= y, axis=1) & np.any(x < y, axis=1)


def _tie_layers(cls: np.ndarray, ids: np.ndarray, tiebreak: np.ndarray | None) -> np.ndarray:
    """Front offset of every row inside its class of equal vectors ``[p]``.

    The tie rule orders every pair of a class (a tournament); when it is a total order a row's
    offset is the number of its class that beat it. Without tiebreak or with one finite column it
    is the lexicographic order (tie value, id). With several columns the rule "tie vector
    Pareto-less, else lower id" can be cyclic (a beats b and b beats c by id, c beats a on the
    ties); the pairwise rule then leaves a cycle in no front at all, and here the members of a
    class are instead ranked by how many of it beat them (equal counts share a front).
    """
    p = len(cls)
    if tiebreak is None or (tiebreak.shape[1] == 1 and not np.isnan(tiebreak).any()):
        keys = (ids, cls) if tiebreak is None else (ids, tiebreak[:, 0], cls)
        order = np.lexsort(keys)
        c = cls[order]
        first = np.searchsorted(c, c)  # index of the first row of each row's class in ``order``
        out = np.empty(p, dtype=np.int64)
        out[order] = np.arange(p) - first
        return out
    order = np.lexsort((ids, cls))
    c = cls[order]
    first = np.searchsorted(c, c)
    size = np.searchsorted(c, c, side="right") - first
    # every ordered pair (i, j), i != j, of each class: row i of ``order`` against the rows of its class
    reps = size
    i = np.repeat(np.arange(p), reps)
    j = np.repeat(first, reps) + (np.arange(len(i)) - np.repeat(np.cumsum(reps) - reps, reps))
    pair = i != j
    i, j = order[i[pair]], order[j[pair]]
    ti, tj = tiebreak[i], tiebreak[j]
    i_wins = _pareto_less_pairs(ti, tj) | (~_pareto_less_pairs(tj, ti) & (ids[i] < ids[j]))
    beaten = np.bincount(j[i_wins], minlength=p)
    sorted_beaten = np.sort(beaten[order] + c * p)  # within each class, ascending
    if np.array_equal(sorted_beaten - c * p, np.arange(p) - first):
        return beaten
    # a cyclic class: dense rank of the counts within the class
    key = cls * (p + 1) + beaten
    u, inv = np.unique(key, return_inverse=True)
    cls_of_u = u // (p + 1)
    first_u = np.searchsorted(cls_of_u, cls_of_u)
    return (np.arange(len(u)) - first_u)[inv.ravel()]


def _front_index(vectors: np.ndarray, ids: np.ndarray, tiebreak: np.ndarray | None) -> np.ndarray:
    """Front of every row ``[p]`` (0: non-dominated) under ``dominates``."""
    w, cls = _classes(vectors)
    tie = _tie_layers(cls, ids, tiebreak)
    height = np.zeros(len(w), dtype=np.int64)
    np.maximum.at(height, cls, tie)
    return _class_layers(w, height)[cls] + tie


def _check(vectors: np.ndarray, ids: np.ndarray) -> None:
    if len(set(ids.tolist())) != len(ids):  # (np.unique sorts: 3 times the cost at a population of 100)
        raise ValueError("ids must be distinct")
    if not np.all(np.isfinite(vectors)):
        raise ValueError("the vectors must be finite (a failure scores a large finite value)")


def fronts(vectors: np.ndarray, ids: np.ndarray, tiebreak: np.ndarray | None = None) -> list[list[int]]:
    """Non-dominated sorting: lists of row indices, front 0 first, each sorted by id.

    vectors ``[p, d]`` minimised, finite; ids ``[p]`` distinct; tiebreak ``[p, e]`` or None (see
    ``dominates``). The fronts are those of peeling the ``dominates`` relation (a row's front is
    the longest chain of rows dominating it), computed over the distinct vectors at once: O(u^2 d)
    numpy comparisons for u distinct vectors plus one pass per front.
    """
    vectors = np.asarray(vectors, dtype=float) + 0.0  # -0.0 becomes 0.0 (they compare equal)
    if vectors.ndim == 1:
        vectors = vectors[:, None]
    ids = np.asarray(ids)
    if tiebreak is not None:
        tiebreak = np.asarray(tiebreak, dtype=float).reshape(len(ids), -1)
    _check(vectors, ids)
    if len(vectors) == 0:
        return []
    if vectors.shape[1] == 2 and (tiebreak is None or (tiebreak.shape[1] == 1 and not np.isnan(tiebreak).any())):
        return _fronts_2d(vectors, ids, tiebreak)
    front = _front_index(vectors, ids, tiebreak)
    order = np.lexsort((ids, front))
    cuts = np.flatnonzero(np.diff(front[order])) + 1
    return [part.tolist() for part in np.split(order, cuts)]


def _fronts_2d(vectors: np.ndarray, ids: np.ndarray, tiebreak: np.ndarray | None) -> list[list[int]]:
    """``fronts`` of two columns (age and one objective: the single-gate run), one tie column at
    most: a sweep instead of the dominance matrix (a tenth of its time at a population of 50).

    In the order (a, b, tie, id) a row can only be dominated by rows before it, and a row q
    before p dominates p exactly when q.b <= p.b (then q.a <= p.a, and equal vectors are
    decided by the tie and the id, which the order already follows). Front k's smallest b so
    far never exceeds front k+1's (each member of k+1 has a dominator in k), so p's front, the
    longest chain of its dominators, is the number of fronts whose smallest b is <= p.b.
    """
    a, b = vectors[:, 0], vectors[:, 1]
    keys = (ids, b, a) if tiebreak is None else (ids, tiebreak[:, 0], b, a)
    order = np.lexsort(keys).tolist()
    bs = b.tolist()
    lows: list[float] = []  # the smallest b of each front so far (non-decreasing)
    out: list[list[int]] = []
    for i in order:
        v = bs[i]
        f = bisect.bisect_right(lows, v)
        if f == len(lows):
            lows.append(v)
            out.append([i])
        else:
            lows[f] = v  # v < lows[f] (bisect_right)
            out[f].append(i)
    idl = ids.tolist()
    return [sorted(f, key=idl.__getitem__) for f in out]


def crowding(vectors: np.ndarray) -> np.ndarray:
    """NSGA-II crowding distance of each row of ``[p, d]`` within its front (extremes inf)."""
    p, d = vectors.shape
    dist = np.zeros(p)
    if p <= 2:
        return np.full(p, np.inf)
    for c in range(d):
        order = np.argsort(vectors[:, c], kind="stable")
        lo, hi = vectors[order[0], c], vectors[order[-1], c]
        dist[order[0]] = dist[order[-1]] = np.inf
        if hi == lo:
            continue
        gaps = (vectors[order[2:], c] - vectors[order[:-2], c]) / (hi - lo)
        dist[order[1:-1]] += gaps
    return dist


@dataclass
class Selection:
    keep: list[int]  # row indices of the survivors, sorted by id
    rank: np.ndarray  # [p] front index of every candidate (0: non-dominated on age + objectives)


FILLS = ("fronts", "objectives")


def _fill(fs: list[list[int]], vectors: np.ndarray, ids: np.ndarray, size: int, keep: list[int]) -> None:
    """Append whole fronts of ``fs`` to ``keep`` while they fit, the first that does not cut by crowding."""
    for f in fs:
        if len(keep) + len(f) <= size:
            keep.extend(f)
            continue
        room = size - len(keep)
        if room > 0:
            cd = crowding(vectors[f])
            order = np.lexsort((ids[f], -cd))  # larger distance first, ties by lower id
            keep.extend(f[j] for j in order[:room].tolist())
        break


def select(ages: np.ndarray, objectives: np.ndarray, ids: np.ndarray, size: int,
           tiebreak: np.ndarray | None = None, fill: str = "fronts") -> Selection:
    """Bring ``p`` candidates back to ``size`` by the rule in the module docstring.

    ages ``[p]``, objectives ``[p, k]`` (minimised), ids ``[p]`` distinct; tiebreak ``[p, e]``
    (minimised) decides between equal (age, objectives) vectors before the id does.
    """
    ages = np.asarray(ages, dtype=float)
    vectors = np.column_stack([ages, np.asarray(objectives, dtype=float)])
    ids = np.asarray(ids)
    if tiebreak is not None:
        tiebreak = np.asarray(tiebreak, dtype=float).reshape(len(ids), -1)
    fs = fronts(vectors, ids, tiebreak)
    ranks = [0] * len(ids)  # in Python: one numpy assignment per front cost more at small populations
    for r, f in enumerate(fs):
        for i in f:
            ranks[i] = r
    rank = np.array(ranks, dtype=int)
    keep: list[int] = []
    if fill == "fronts":
        _fill(fs, vectors, ids, size, keep)
    elif fill == "objectives":
        _fill(fs[:1], vectors, ids, size, keep)
        out = np.ones(len(ids), dtype=bool)
        out[keep] = False
        rest = np.flatnonzero(out)
        if len(keep) < size and len(rest):
            objs = vectors[rest, 1:]
            sub = fronts(objs, ids[rest], None if tiebreak is None else tiebreak[rest])
            chosen: list[int] = []
            _fill(sub, objs, ids[rest], size - len(keep), chosen)
            keep.extend(int(rest[j]) for j in chosen)
    else:
        raise ValueError(f"fill must be one of {', '.join(FILLS)}, got {fill!r}")
    return Selection(sorted(keep, key=lambda i: ids[i]), rank)


def pareto_front(objectives: np.ndarray, ids: np.ndarray) -> list[int]:
    """Row indices non-dominated on the objectives alone (no age), ties to the lower id: ``fronts(...)[0]``,
    sorted by id, without the later fronts (the loop asks for it every generation)."""
    vectors = np.asarray(objectives, dtype=float) + 0.0
    if vectors.ndim == 1:
        vectors = vectors[:, None]
    ids = np.asarray(ids)
    _check(vectors, ids)
    if len(vectors) == 0:
        return []
    if vectors.shape[1] == 1:  # one objective: the lowest value, of its ties the lowest id
        return [int(np.lexsort((ids, vectors[:, 0]))[0])]
    w, cls = _classes(vectors)
    dominated = np.zeros(len(w), dtype=bool)
    for a in range(0, len(w), _BLOCK):
        lo, blk = _dominance_rows(w, np.arange(a, min(len(w), a + _BLOCK)))
        dominated[lo:] |= blk.any(axis=0)
    # of equal vectors only the lowest id is not dominated (``dominates`` without tiebreak)
    order = np.lexsort((ids, cls))
    c = cls[order]
    first = np.ones(len(c), dtype=bool)
    first[1:] = c[1:] != c[:-1]
    rows = order[first & ~dominated[c]]
    return rows[np.argsort(ids[rows], kind="stable")].tolist()


def knee(objectives: np.ndarray) -> int:
    """Index of the knee of a front ``[q, k]``: each objective scaled to [0, 1] over the front
    (its ideal and nadir), the point nearest the utopia point (all zeros); ties to the first row."""
    f = np.asarray(objectives, dtype=float)
    lo, hi = f.min(axis=0), f.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    d = np.sqrt((((f - lo) / span) ** 2).sum(axis=1))
    return int(np.argmin(d))
