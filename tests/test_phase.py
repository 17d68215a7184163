"""A phase offset between the inputs: input 2 follows a*sin(omega t + phase) in x and stays put in y."""
import numpy as np

from granwork.evaluation import run_scene
from granwork.md.engine import LammpsEngine
from granwork.system.material import from_dict
from granwork.system.model import model_for


def test_phase_shifted_input_is_held_in_y_and_follows_the_sine(best_seed1):
    m = from_dict(dict(best_seed1, phase=0.7))
    model = model_for("published", steps=2000)
    e = LammpsEngine()
    run = run_scene(e, m, model, (("11", 10.0),), tracked=[m.input2])
    x = run.traces[0].x[0]
    t = model.timestep(m.lattice) * np.arange(model.steps)
    expected = run.relaxed[m.input2, 0] + model.amplitude * np.sin(10.0 * t + 0.7)
    assert np.max(np.abs(x[1:] - expected[1:])) < 1e-12  # step 0 is the relaxed place
    final = e._atoms("x", m.n)
    assert abs(final[m.input2, 1] - run.relaxed[m.input2, 1]) < 1e-15
    e.close()
