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
                                             model.amplitude, m.phase if m.phase is not None else model.phase)[0])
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


def test_a_runs_windows_read_what_its_analysis_solved(best_seed1, monkeypatch):
    # granwork.adaptive reads the halves and windows of a run through models that differ only in
    # steps and discard: they reuse the packing's Hessian and responses; a damping does not
    best = from_dict(best_seed1)
    model = model_for().for_omegas(best.lattice, [10.0])
    pos = LinearEngine().relax(best, model).relaxed
    monkeypatch.setattr(discrete, "_KEPT", type(discrete._KEPT)())
    built = []
    real = linear._hessian_auto
    monkeypatch.setattr(linear, "_hessian_auto", lambda *a, **k: built.append(1) or real(*a, **k))
    first = discrete.correction(best, model, pos, [10.0], [best.output_index])
    again = discrete.correction(best, replace(model, steps=model.steps // 2, discard=0.1), pos, [10.0],
                                [best.output_index])
    assert len(built) == 1 and len(discrete._KEPT) == 3  # one Hessian, the two responses
    assert np.array_equal(first[10.0], again[10.0])
    discrete.responses(best, replace(model, damping=0.5), pos, [10.0], True)
    assert len(built) == 1 and len(discrete._KEPT) == 4  # the same Hessian, a new response


def test_a_kept_sparse_hessian_is_read_only(best_seed1):
    import scipy.sparse
    best = from_dict(best_seed1)
    model = model_for()
    pos = LinearEngine().relax(best, model).relaxed
    H = discrete._kept(("test-sparse", pos.tobytes()), lambda: scipy.sparse.csr_matrix(np.eye(4)))
    with pytest.raises(ValueError):
        H.data[0] = 2.0
