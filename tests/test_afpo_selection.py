"""The vectorised non-dominated sorting and selection against the pairwise implementation they replace.

The oracle below is the selection code as it was before vectorising (pairwise ``dominates`` calls,
Kahn peeling, Python sorts), kept here only to check the new code on many random populations.
"""
import numpy as np
import pytest

from granwork.evolution import afpo
from granwork.evolution.afpo import crowding, dominates, fronts, pareto_front, select


# --- the oracle: the pairwise implementation, verbatim --------------------------------------

def _all_covered(fs, p):
    return sorted(i for f in fs for i in f) == list(range(p))


def oracle_fronts(vectors, ids, tiebreak=None):
    p = len(vectors)
    tb = (lambda i: None) if tiebreak is None else (lambda i: tiebreak[i])
    dominated_by = [0] * p
    dominating = [[] for _ in range(p)]
    for i in range(p):
        for j in range(i + 1, p):
            if dominates(vectors[i], vectors[j], ids[i], ids[j], tb(i), tb(j)):
                dominating[i].append(j)
                dominated_by[j] += 1
            elif dominates(vectors[j], vectors[i], ids[j], ids[i], tb(j), tb(i)):
                dominating[j].append(i)
                dominated_by[i] += 1
    out = []
    current = [i for i in range(p) if dominated_by[i] == 0]
    while current:
        out.append(sorted(current, key=lambda i: ids[i]))
        nxt = []
        for i in current:
            for j in dominating[i]:
                dominated_by[j] -= 1
                if dominated_by[j] == 0:
                    nxt.append(j)
        current = nxt
    return out


def _oracle_fill(fs, vectors, ids, size, keep):
    for f in fs:
        if len(keep) + len(f) <= size:
            keep.extend(f)
            continue
        room = size - len(keep)
        if room > 0:
            cd = crowding(vectors[f])  # unchanged by the vectorisation: the oracle checks fronts and cut
            order = sorted(range(len(f)), key=lambda j: (-cd[j], ids[f[j]]))
            keep.extend(f[j] for j in order[:room])
        break


def oracle_select(ages, objectives, ids, size, tiebreak=None, fill="fronts"):
    ages = np.asarray(ages, dtype=float)
    vectors = np.column_stack([ages, np.asarray(objectives, dtype=float)])
    ids = np.asarray(ids)
    if tiebreak is not None:
        tiebreak = np.asarray(tiebreak, dtype=float).reshape(len(ids), -1)
    fs = oracle_fronts(vectors, ids, tiebreak)
    rank = np.full(len(ids), -1, dtype=int)  # -1: in no front (the oracle's cyclic-tie hole)
    for r, f in enumerate(fs):
        rank[f] = r
    keep = []
    covered = _all_covered(fs, len(ids))  # False: a cyclic tie left rows in no front
    if fill == "fronts":
        _oracle_fill(fs, vectors, ids, size, keep)
    else:
        _oracle_fill(fs[:1], vectors, ids, size, keep)
        rest = np.array(sorted(set(range(len(ids))) - set(keep)), dtype=int)
        if len(keep) < size and len(rest):
            objs = vectors[rest, 1:]
            sub = oracle_fronts(objs, ids[rest], None if tiebreak is None else tiebreak[rest])
            covered = covered and _all_covered(sub, len(rest))
            chosen = []
            _oracle_fill(sub, objs, ids[rest], size - len(keep), chosen)
            keep.extend(int(rest[j]) for j in chosen)
    return sorted(keep, key=lambda i: ids[i]), rank, covered


# --- random populations ---------------------------------------------------------------------

def random_population(rng, p, k, tie_cols):
    """Ages and objectives on coarse grids (many ties and duplicated vectors), shuffled distinct ids,
    and optional tiebreak values ``[p, tie_cols]`` on a grid too (ties among the ties)."""
    levels = int(rng.choice([2, 3, 5, 50]))
    ages = rng.integers(0, int(rng.choice([2, 4, 20])), p)
    objs = rng.integers(0, levels, (p, k)) / levels
    if rng.random() < 0.3:  # duplicated rows: children equal to their parents
        src = rng.integers(0, p, p // 3)
        dst = rng.integers(0, p, p // 3)
        ages[dst], objs[dst] = ages[src], objs[src]
    ids = rng.permutation(10 * p)[:p] + 100
    tie = None
    if tie_cols:
        tie = objs[:, :tie_cols] + rng.integers(-2, 3, (p, tie_cols)) * 0.01
    return ages, objs, ids, tie


@pytest.mark.parametrize("k", [1, 2, 3])
def test_fronts_equal_the_pairwise_oracle(k):
    rng = np.random.default_rng(100 + k)
    checked = 0
    for trial in range(80):
        p = int(rng.integers(1, 45))
        tie_cols = int(rng.choice([0, 1, k]))
        ages, objs, ids, tie = random_population(rng, p, k, tie_cols)
        vec = np.column_stack([ages, objs]).astype(float)
        want = oracle_fronts(vec, ids, tie)
        if not _all_covered(want, p):
            continue  # a cyclic tie (the oracle leaves rows in no front): its own test below
        assert fronts(vec, ids, tie) == want, (trial, p, k, tie_cols)
        assert pareto_front(objs, ids) == oracle_fronts(objs.astype(float), ids)[0]
        checked += 1
    assert checked > 60


@pytest.mark.parametrize("fill", ["fronts", "objectives"])
@pytest.mark.parametrize("k", [1, 2, 3])
def test_select_equals_the_pairwise_oracle(k, fill):
    rng = np.random.default_rng(7 * k + (fill == "objectives"))
    checked = 0
    for trial in range(80):
        p = int(rng.integers(2, 60))
        tie_cols = int(rng.choice([0, 1, k]))
        ages, objs, ids, tie = random_population(rng, p, k, tie_cols)
        size = int(rng.integers(1, p + 1))
        keep, rank, covered = oracle_select(ages, objs, ids, size, tie, fill)
        if not covered:
            continue
        sel = select(ages, objs, ids, size, tiebreak=tie, fill=fill)
        assert sel.keep == keep, (trial, p, size)
        assert np.array_equal(sel.rank, rank)
        assert len(sel.keep) == size
        checked += 1
    assert checked > 60


def test_select_equals_the_oracle_on_continuous_values_and_large_pools():
    # unrounded objectives: hardly any ties, long fronts cut by crowding
    rng = np.random.default_rng(11)
    for k, p in ((1, 300), (2, 200), (3, 120)):
        ages = rng.integers(0, 30, p)
        objs = rng.random((p, k))
        ids = rng.permutation(p) * 3
        for fill in ("fronts", "objectives"):
            keep, rank, _ = oracle_select(ages, objs, ids, p // 2, None, fill)
            sel = select(ages, objs, ids, p // 2, fill=fill)
            assert sel.keep == keep and np.array_equal(sel.rank, rank)


def test_dominance_matrix_recomputed_rows_give_the_same_fronts(monkeypatch):
    # above _STORE_MAX_CLASSES the dominance rows are recomputed block by block instead of kept
    rng = np.random.default_rng(5)
    ages, objs, ids, tie = random_population(rng, 700, 2, 1)
    vec = np.column_stack([ages, objs]).astype(float)
    kept = fronts(vec, ids, tie)
    monkeypatch.setattr(afpo, "_STORE_MAX_CLASSES", 10)
    monkeypatch.setattr(afpo, "_BLOCK", 7)
    assert fronts(vec, ids, tie) == kept == oracle_fronts(vec, ids, tie)


def test_negative_zero_equals_zero():
    vec = np.array([[0.0, -0.0], [0.0, 0.0], [1.0, 0.0]])
    ids = np.array([5, 2, 9])
    assert fronts(vec, ids) == oracle_fronts(vec, ids) == [[1], [0], [2]]


def test_cyclic_ties_still_give_every_candidate_a_front():
    # three equal vectors, ids 0 < 1 < 2; ties (1, 1), (2, -1), (0, 0): 0 beats 1 and 1 beats 2 by
    # id (their ties are incomparable), 2 beats 0 on the ties: the pairwise code put none of them in a front
    vec = np.array([[1.0, 0.5]] * 3 + [[2.0, 0.6]])
    ids = np.array([0, 1, 2, 3])
    tie = np.array([[1.0, 1.0], [2.0, -1.0], [0.0, 0.0], [0.0, 0.0]])
    assert oracle_fronts(vec, ids, tie) == []
    fs = fronts(vec, ids, tie)
    assert fs == [[0, 1, 2], [3]]  # each beaten once: one shared front, then the dominated one
    sel = select(vec[:, 0], vec[:, 1:], ids, 2, tiebreak=tie)
    assert sel.keep == [0, 2] and len(sel.keep) == 2  # the front cut by crowding (extremes of the tie)


def test_bad_input_refused():
    with pytest.raises(ValueError):
        fronts(np.array([[0.0, np.nan], [1.0, 0.0]]), np.array([0, 1]))
    with pytest.raises(ValueError):
        fronts(np.array([[0.0], [1.0]]), np.array([3, 3]))
    assert fronts(np.zeros((0, 2)), np.zeros(0, int)) == []


@pytest.mark.parametrize("k", [1, 2, 3])
def test_pareto_front_is_the_first_front_of_large_pools(k):
    # more distinct vectors than one block of dominance rows (afpo._BLOCK), many exact ties
    rng = np.random.default_rng(7 + k)
    objs = np.round(rng.uniform(0, 1, (1500, k)), 2)
    ids = rng.permutation(5000)[:1500]
    assert pareto_front(objs, ids) == fronts(objs, ids)[0]


def test_two_column_sweep_equals_the_dominance_matrix():
    # fronts() of (age, one objective) takes the sweep (afpo._fronts_2d); the matrix path is the reference
    rng = np.random.default_rng(23)
    for trial in range(300):
        p = int(rng.integers(1, 160))
        ages, objs, ids, tie = random_population(rng, p, 1, int(rng.choice([0, 1])))
        vec = np.column_stack([ages, objs]).astype(float)
        if rng.random() < 0.2:
            vec[:, 1] = rng.random(p)  # continuous: hardly a tie
        front = afpo._front_index(vec, ids, tie)
        order = np.lexsort((ids, front))
        cuts = np.flatnonzero(np.diff(front[order])) + 1
        assert fronts(vec, ids, tie) == [part.tolist() for part in np.split(order, cuts)], trial


def test_one_objective_pareto_front_is_the_first_front():
    # pareto_front of one column takes the shortcut (the lowest value, then the lowest id)
    rng = np.random.default_rng(29)
    for trial in range(200):
        p = int(rng.integers(1, 120))
        objs = rng.integers(0, int(rng.choice([1, 3, 50])), (p, 1)) / 7.0
        if rng.random() < 0.3:
            objs[rng.integers(0, p)] = -0.0
        ids = rng.permutation(5 * p)[:p]
        assert pareto_front(objs, ids) == fronts(objs, ids)[0] == oracle_fronts(objs + 0.0, ids)[0], trial
