"""AFPO: dominance with ties, fronts, selection back to size, the knee, mutation and lineage."""
import numpy as np
import pytest

from granwork.evolution import afpo
from granwork.evolution.afpo import GenomeSpace, dominates, fronts, knee, mutate, random_genome, select
from granwork.system.material import from_dict


def test_dominance_needs_one_strictly_better():
    assert dominates(np.array([1, 0.5]), np.array([2, 0.5]), 9, 1)
    assert not dominates(np.array([1, 0.6]), np.array([2, 0.5]), 0, 1)  # a trade-off
    assert not dominates(np.array([2, 0.5]), np.array([1, 0.5]), 0, 1)


def test_equal_vectors_lower_id_dominates():
    v = np.array([3.0, 0.2])
    assert dominates(v, v.copy(), 4, 7)
    assert not dominates(v, v.copy(), 7, 4)


def test_fronts_sorted_and_complete():
    vec = np.array([[0, 0.9], [1, 0.5], [1, 0.5], [2, 0.6], [3, 0.1]], dtype=float)
    ids = np.array([10, 11, 12, 13, 14])
    fs = fronts(vec, ids)
    assert fs[0] == [0, 1, 4]  # [1, 0.5] twin with id 12 is dominated by id 11
    assert fs[1] == [2]
    assert fs[2] == [3]
    assert sorted(i for f in fs for i in f) == list(range(5))


def test_select_removes_dominated_first_and_keeps_size():
    rng = np.random.default_rng(0)
    ages = rng.integers(0, 20, 40)
    objs = np.round(rng.random((40, 1)), 2)
    ids = np.arange(100, 140)
    sel = select(ages, objs, ids, 20)
    assert len(sel.keep) == 20
    kept = set(sel.keep)
    # nobody removed is in a better front than anybody kept
    worst_kept = max(sel.rank[i] for i in kept)
    assert all(sel.rank[i] >= worst_kept for i in range(40) if i not in kept)
    assert all(sel.rank[i] == 0 for i in range(40) if sel.rank[i] == 0 and i in kept)
    # every non-dominated candidate survives when the front fits
    front0 = [i for i in range(40) if sel.rank[i] == 0]
    if len(front0) <= 20:
        assert set(front0) <= kept


def test_select_youngest_survives_even_when_worst():
    ages = np.array([5, 5, 5, 0])
    objs = np.array([[0.1], [0.2], [0.3], [0.9]])
    sel = select(ages, objs, np.array([0, 1, 2, 3]), 2)
    assert sel.keep == [0, 3]  # the best and the age-0 newcomer


def test_select_duplicate_genome_twin_removed():
    # two copies of one genome with the same age and score: the later id goes
    ages = np.array([2, 2, 1])
    objs = np.array([[0.4], [0.4], [0.5]])
    sel = select(ages, objs, np.array([7, 3, 9]), 2)
    assert sel.keep == [1, 2]  # ids 3 and 9


def test_select_overfull_front_cut_by_crowding_deterministically():
    # a front of 5 trade-offs, room for 3: the two extremes and the most isolated middle one
    ages = np.array([0, 1, 2, 3, 10])
    objs = np.array([[0.9], [0.8], [0.7], [0.6], [0.1]])
    sel = select(ages, objs, np.arange(5), 3)
    assert sel.keep == [0, 3, 4]
    assert select(ages, objs, np.arange(5), 3).keep == sel.keep


def test_select_rejects_repeated_ids():
    with pytest.raises(ValueError):
        select(np.array([0, 1]), np.array([[0.1], [0.2]]), np.array([1, 1]), 1)


def test_knee_nearest_normalised_utopia():
    front = np.array([[0.1, 0.9], [0.4, 0.35], [0.9, 0.1], [0.3, 0.6]])
    assert knee(front) == 1
    assert knee(front * [1, 100]) == 1  # invariant to the objectives' scales


def test_random_genome_valid_and_on_grid():
    rng = np.random.default_rng(3)
    space = GenomeSpace()
    for _ in range(50):
        m = random_genome(space, rng)
        from_dict(m.to_dict())  # validates ports and ranges
        k = np.array(m.stiffness)
        assert np.all((k >= 1) & (k <= 10))
        assert np.allclose(k * 10, np.round(k * 10))
        assert {m.input1, m.input2}.isdisjoint({3, 27}) and m.input1 != m.input2


def test_mutation_changes_exactly_one_gene_on_the_grid():
    rng = np.random.default_rng(5)
    space = GenomeSpace()
    m = random_genome(space, rng)
    kinds = {"k": 0, "port": 0}
    for _ in range(2000):
        c = mutate(m, space, rng)
        assert c != m
        dk = np.flatnonzero(np.array(c.stiffness) != np.array(m.stiffness))
        dports = (c.input1 != m.input1) + (c.input2 != m.input2)
        assert len(dk) + dports == 1
        if len(dk):
            kinds["k"] += 1
            v = c.stiffness[dk[0]]
            assert 1 <= v <= 10 and round(v, 1) == v
            assert abs(v - m.stiffness[dk[0]]) < 0.65  # sigma 0.1 noise
        else:
            kinds["port"] += 1
            assert {c.input1, c.input2}.isdisjoint({3, 27}) and c.input1 != c.input2
        m = c
    assert 0.72 < kinds["k"] / 2000 < 0.78  # the published 75 / 25 split


def test_mutation_clips_to_the_stiffness_range():
    space = GenomeSpace(p_stiffness=1.0)
    rng = np.random.default_rng(1)
    base = from_dict({"stiffness": [10.0] * 15 + [1.0] * 15, "input1": 0, "input2": 1})
    for _ in range(300):
        c = mutate(base, space, rng)
        assert all(1.0 <= v <= 10.0 for v in c.stiffness)
        assert c != base


def test_extra_genes_mutate_on_their_grids():
    space = GenomeSpace(evolve_omega=True, evolve_phase=True, evolve_output=True, omega_range=(5.0, 25.0))
    rng = np.random.default_rng(2)
    m = random_genome(space, rng)
    seen = set()
    for _ in range(1500):
        c = mutate(m, space, rng)
        assert c != m
        assert 5.0 <= c.omega <= 25.0 and round(c.omega, 1) == c.omega
        assert 0 <= c.phase < 2 * np.pi and round(c.phase, 2) == c.phase
        assert len({c.source_index, c.output_index, c.input1, c.input2}) == 4
        for g in ("omega", "phase", "output", "input1", "input2"):
            if getattr(c, g) != getattr(m, g):
                seen.add(g)
        from_dict(c.to_dict() | {"rows": 5, "cols": 6})
        m = c
    assert seen == {"omega", "phase", "output", "input1", "input2"}


def test_large_lattice_genome():
    space = GenomeSpace(rows=10, cols=10)
    m = random_genome(space, np.random.default_rng(0))
    assert len(m.stiffness) == 100 and m.output_index == 95 and m.source_index == 5
    c = mutate(m, space, np.random.default_rng(1))
    assert c != m and c.rows == 10


def test_genome_key_equal_for_equal_genomes():
    a = from_dict({"stiffness": [2.5] * 30, "input1": 0, "input2": 1})
    b = from_dict({"stiffness": [2.5] * 30, "input1": 0, "input2": 1, "fitness": 0.3})
    c = from_dict({"stiffness": [2.5] * 30, "input1": 1, "input2": 0})
    assert afpo.genome_key(a) == afpo.genome_key(b) != afpo.genome_key(c)


# --- tie-breaking values (experiment [selection] fitness = "tiebreak") -------------------------

def test_tiebreak_decides_equal_vectors_before_the_id():
    v = np.array([3.0, 0.15])
    # without a tiebreak the lower id wins; with one, the lower tie value wins
    assert dominates(v, v.copy(), 4, 7) and not dominates(v, v.copy(), 7, 4)
    assert dominates(v, v.copy(), 7, 4, np.array([0.149]), np.array([0.152]))
    assert not dominates(v, v.copy(), 4, 7, np.array([0.152]), np.array([0.149]))
    # equal tie values: back to the id
    assert dominates(v, v.copy(), 4, 7, np.array([0.15]), np.array([0.15]))
    # a tiebreak never overrides strict dominance on the vectors
    assert dominates(np.array([2.0, 0.15]), v, 9, 1, np.array([0.9]), np.array([0.1]))
    assert not dominates(v, np.array([2.0, 0.15]), 1, 9, np.array([0.1]), np.array([0.9]))


def test_select_tiebreak_keeps_the_child_nearer_the_gate():
    # parent (id 3) and its neutral child (id 9): same age, same rounded F; the child is better unrounded
    ages = np.array([2, 2, 0])
    objs = np.array([[0.15], [0.15], [0.9]])
    raw = np.array([[0.1512], [0.1461], [0.9]])
    ids = np.array([3, 9, 20])
    assert select(ages, objs, ids, 2).keep == [0, 2]  # the published rule: the older id
    assert select(ages, objs, ids, 2, tiebreak=raw).keep == [1, 2]  # the tiebreak: the child
    assert select(ages, objs, ids, 2, tiebreak=raw[:, 0]).keep == [1, 2]  # [p] accepted too


def test_fill_objectives_keeps_the_age_front_then_the_fittest():
    # three age layers (a lineage keeps its founder's age): 0.10-0.15 at age 9, 0.30-0.33 at age 3,
    # the newcomer 0.9 at age 0. "fronts" gives every layer a share; "objectives" keeps the
    # (age, F) front (0.10, 0.30, 0.9) and fills by F.
    ages = np.array([9, 9, 9, 9, 3, 3, 3, 3, 0])
    objs = np.array([[0.10], [0.11], [0.12], [0.15], [0.30], [0.31], [0.32], [0.33], [0.9]])
    ids = np.arange(9)
    assert select(ages, objs, ids, 6).keep == [0, 1, 2, 4, 5, 8]  # 2 of 4, 2 of 4, the newcomer
    assert select(ages, objs, ids, 6, fill="objectives").keep == [0, 1, 2, 3, 4, 8]
    assert select(ages, objs, ids, 6, fill="fronts").keep == select(ages, objs, ids, 6).keep
    with pytest.raises(ValueError):
        select(ages, objs, ids, 6, fill="best")


def test_fill_objectives_front_larger_than_the_population_cut_by_crowding():
    ages = np.array([0, 1, 2, 3, 10])
    objs = np.array([[0.9], [0.8], [0.7], [0.6], [0.1]])
    assert select(ages, objs, np.arange(5), 3, fill="objectives").keep == [0, 3, 4]


def test_fill_objectives_two_objectives_and_tiebreak():
    # after the age-fitness front, the rest by fronts on the objectives alone, ties by the tiebreak
    ages = np.array([0, 5, 5, 5, 5])
    objs = np.array([[0.9, 0.9], [0.1, 0.5], [0.2, 0.6], [0.2, 0.6], [0.5, 0.1]])
    raw = np.array([[0.9, 0.9], [0.1, 0.5], [0.204, 0.6], [0.196, 0.6], [0.5, 0.1]])
    ids = np.arange(5)
    assert select(ages, objs, ids, 4, fill="objectives").keep == [0, 1, 2, 4]
    assert select(ages, objs, ids, 4, tiebreak=raw, fill="objectives").keep == [0, 1, 3, 4]


def test_mutation_stream_is_pinned():
    # the genomes a seed gives are the record of every run in the README: a faster mutation must
    # draw the same numbers (sha256 of 2 x 3000 mutated genomes' keys, made before rng.choice of a
    # port was replaced by the integer draw it makes)
    import hashlib

    from granwork.evolution.afpo import genome_key
    h = hashlib.sha256()
    for space in (GenomeSpace(), GenomeSpace(evolve_omega=True, evolve_phase=True, evolve_output=True,
                                             omega_range=(5.0, 25.0))):
        rng = np.random.default_rng(11)
        m = random_genome(space, rng)
        for _ in range(3000):
            m = mutate(m, space, rng)
            h.update(genome_key(m).encode())
        h.update(str(rng.random()).encode())
    assert h.hexdigest() == "0010977c09969ace96f866393b59bb7b1f9ac68b5d59acd497b52395637425d1"
