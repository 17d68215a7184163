"""The discrete linear model's kept analyses (granwork.linear.discrete): LAMMPS-free."""
from dataclasses import replace

import numpy as np
import pytest

from granwork.linear import discrete, packing as linear
from granwork.linear.engine import LinearEngine
from granwork.system.contact import law as contact_law
from granwork.system.material import from_dict
from granwork.system.model import model_for


def _fresh(m, model, pos, omegas, exact):
    # what responses computed before it kept anything: its own Hessian, one solve per omega
    lat = m.lattice
    H = linear._hessian_auto(pos, m.k, lat.diameter, lat.lx, lat.ly, model.mixing, contact_law(model))
    out = []
    for w in omegas:
        mass, damping = discrete.mass_and_damping(model, m, w) if exact else (model.mass, model.damping)
        out.append(linear.steady_state_cases(H, mass, damping, [w], m.source_index, m.input1, m.input2,
                                             model.amplitude, model.phase)[0])
    return np.array(out)


@pytest.mark.parametrize("exact", [False, True])
def test_kept_responses_are_the_fresh_ones_for_every_key(best_seed1, exact):
    best = from_dict(best_seed1)
    model = model_for().for_omegas(best.lattice, [10.0])
    pos = LinearEngine().relax(best, model).relaxed
    other_pos = pos.copy()
    other_pos[7, 0] += 1e-6
    variants = [(best, model, pos, [10.0]), (best, model, pos, [20.0]),
                (best, replace(model, damping=0.5), pos, [10.0]), (best, model, other_pos, [10.0]),
                (best.with_(stiffness=[2.0] + list(best.stiffness[1:])), model, pos, [10.0]),
                (best.with_(input1=best.input2, input2=best.input1), model, pos, [10.0])]
    for _ in range(2):  # the second pass reads what the first kept
        for m, mod, p, ws in variants:
            u = discrete.responses(m, mod, p, ws, exact)
            assert np.array_equal(u, _fresh(m, mod, p, ws, exact))
            assert not u.flags.writeable  # shared between callers
    with pytest.raises(ValueError):
        u[0, 0, 0, 0] = 0.0


def test_kept_analyses_stay_within_their_byte_bound(best_seed1, monkeypatch):
    best = from_dict(best_seed1)
    model = model_for().for_omegas(best.lattice, [10.0])
    pos = LinearEngine().relax(best, model).relaxed
    monkeypatch.setattr(discrete, "_KEPT", type(discrete._KEPT)())
    monkeypatch.setattr(discrete, "_KEPT_BYTES", 1)  # below one entry: only the newest stays
    for w in (10.0, 20.0, 30.0):
        discrete.responses(best, model, pos, [w], False)
        assert len(discrete._KEPT) == 1
    monkeypatch.setattr(discrete, "_KEPT_BYTES", 2**30)
    monkeypatch.setattr(discrete, "_KEPT_SIZE", 3)
    for w in (10.0, 20.0, 30.0, 40.0, 50.0):
        discrete.responses(best, model, pos, [w], True)
    assert len(discrete._KEPT) == 3
