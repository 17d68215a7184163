"""One process evaluating many materials keeps a flat memory (the LAMMPS instance is reused)."""
import numpy as np

from granwork.bench import speed as bench
from granwork.evaluation import evaluate, make_engine
from granwork.system.model import model_for


def test_memory_is_flat_over_a_batch():
    engine = make_engine("lammps")
    model = model_for("published", steps=1000)  # short runs: this is about memory, not physics
    rng = np.random.default_rng(3)
    for m in bench.random_materials(20, rng):
        assert evaluate(m, model, [10.0], engine).ok
    before = bench.rss_mb()
    for m in bench.random_materials(150, rng):
        evaluate(m, model, [10.0], engine)
    assert bench.rss_mb() - before < 15.0  # MB; a leak of one LAMMPS instance or a run's arrays is far more
