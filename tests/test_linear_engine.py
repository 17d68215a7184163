"""The linear engine's cache of relaxed packings and its warm start from the nearest cached one."""
import numpy as np
import pytest

from granwork import afpo
from granwork.bench import mutation_chain
from granwork.linear_engine import LinearEngine
from granwork.model import model_for


@pytest.mark.parametrize("fidelity", ["published", "accurate"])
def test_warm_start_gains_equal_cold_start(fidelity):
    model = model_for(fidelity)
    chain = mutation_chain(120, np.random.default_rng(3), pool_size=5)
    cold, warm = LinearEngine(), LinearEngine(warm_start=True)
    worst = 0.0
    for m in chain:
        gc, pc = cold.gains(m, model, [10.0, 20.0])
        gw, pw = warm.gains(m, model, [10.0, 20.0])
        for w in gc:
            worst = max(worst, float(np.max(np.abs(gw[w] / gc[w] - 1))))
        assert np.max(np.abs(pw - pc)) < 1e-9
    assert worst < 1e-9
    assert warm.stats["warm"] > 0.6 * len(chain)  # the chain's children did start warm
    assert cold.stats["warm"] == 0


def test_warm_start_needs_a_near_cached_packing():
    model = model_for("published")
    eng = LinearEngine(warm_start=True, warm_max_l1=0.5)
    a, b = mutation_chain(2, np.random.default_rng(1))  # two random materials: far apart
    eng.gains(a, model, [10.0])
    eng.gains(b, model, [10.0])
    assert eng.stats["cold"] == 2 and eng.stats["warm"] == 0
    c = afpo.mutate(b, afpo.GenomeSpace(p_stiffness=1.0), np.random.default_rng(0))
    eng.gains(c, model, [10.0])
    assert eng.stats["warm"] == 1


def test_cache_evicts_the_least_recently_used_and_reuses_its_slot():
    model = model_for("published")
    eng = LinearEngine(cache_size=3, warm_start=True)
    chain = mutation_chain(8, np.random.default_rng(2), pool_size=3)
    for m in chain:
        eng.relax(m, model)
    assert len(eng._relaxed) == 3
    assert int((eng._slot_group >= 0).sum()) == 3
    for key, slot in eng._slot.items():  # the table row of every cached packing is its stiffness
        assert np.array_equal(eng._k[slot], np.asarray(key[0]))
    hits = eng.stats["cached"]
    eng.relax(chain[-1], model)
    assert eng.stats["cached"] == hits + 1
