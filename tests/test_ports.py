"""The input-port screen and the polish at several port pairs (granwork.design.ports), LAMMPS-free:
the checking engine handed to the polish is the linear engine (the same engine contract as MD)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from granwork import cli
from granwork.design import multistart as MS
from granwork.design import ports as P
from granwork.evolution import memetic
from granwork.errors import InputError
from granwork.linear.engine import LinearEngine
from granwork.measure.objectives import parse_objectives
from granwork.system.material import from_dict
from granwork.system.model import model_for

OBJS = parse_objectives("nand@10,nand@20")


@pytest.fixture(scope="module")
def material(best_seed1):
    return from_dict(best_seed1)


def test_candidate_pairs_exclude_source_and_output_and_follow_symmetry(material):
    sym = P.candidate_pairs(material, True)
    ordered = P.candidate_pairs(material, False)
    assert len(sym) == 28 * 27 // 2 and len(ordered) == 28 * 27
    for pairs in (sym, ordered):
        assert not {material.source_index, material.output_index} & {i for p in pairs for i in p}
        assert all(a != b for a, b in pairs) and len(set(pairs)) == len(pairs)
    assert all(a < b for a, b in sym)
    assert (29, 2) in ordered and (2, 29) in ordered and (29, 2) not in sym


def test_symmetric_inputs_needs_symmetric_gates_and_a_real_phase():
    assert P.symmetric_inputs(OBJS, 0.0) and P.symmetric_inputs(OBJS, math.pi)
    assert not P.symmetric_inputs(OBJS, 0.5)  # a swap conjugates the phase of input 2
    assert P.same_pair((2, 29), (29, 2), True) and not P.same_pair((2, 29), (29, 2), False)


def test_screen_is_deterministic_and_ranked(material):
    pairs = P.candidate_pairs(material, True)[::40]
    a, info = P.screen(material, model_for(), OBJS, pairs, steps=3, starts=2, seed=5, linear_engine=LinearEngine())
    b, _ = P.screen(material, model_for(), OBJS, pairs, steps=3, starts=2, seed=5, linear_engine=LinearEngine())
    assert [r.pair for r in a] == [r.pair for r in b] and [r.proxy for r in a] == [r.proxy for r in b]
    assert sorted(r.pair for r in a) == sorted(pairs) and info["pairs"] == len(pairs)
    assert [r.proxy for r in a] == sorted(r.proxy for r in a)
    for r in a:  # the proxy is the descent's value plus the opening beyond the linear trust
        assert r.proxy == pytest.approx(r.value + max(0.0, r.estimate - P.LINEAR_TRUST))
        assert r.value >= 0


def test_screen_descent_lowers_the_value_at_the_material(material):
    """The material's own stiffnesses are the first start: the screen's value is at most its error there."""
    from granwork.design.polish import _Problem
    pair = (material.input1, material.input2)
    (row,), _ = P.screen(material, model_for(), OBJS, [pair], steps=5, linear_engine=LinearEngine())
    p = _Problem(material, model_for(), OBJS, None, LinearEngine())
    v0 = float(np.abs(p.targets - p.linear_gains(material.k, False)[0]).max())
    assert row.value < v0


def _polish(material, ports, **kw):
    return P.polish_ports(material, model_for(), OBJS, ports, seed=3, starts=2, hops=2, linear_steps=20,
                          rounds=2, steps=5, max_seconds=600, md_engine=LinearEngine(), **kw)


def test_ports_one_is_the_plain_polish_and_more_ports_never_worse(material):
    one = _polish(material, 1)
    plain = MS.polish_multistart(material, model_for(), OBJS, seed=3, starts=2, hops=2, linear_steps=20, rounds=2,
                                 steps=5, max_seconds=600, md_engine=LinearEngine())
    assert one.after["md"].key == plain.after["md"].key
    assert one.ports["winner"] == [material.input1, material.input2] and one.ports["screen"] == []
    three = _polish(material, 3, screen_steps=2, pairs=P.candidate_pairs(material, True)[::19])
    assert three.after["md"].key <= one.after["md"].key
    assert [r["pair"] for r in three.ports["polished"]][0] == [material.input1, material.input2]
    assert len(three.ports["polished"]) == 3 and len(three.ports["screen"]) == 20
    assert three.ports["winner"] == [three.material.input1, three.material.input2]
    assert three.before["md"].key == one.before["md"].key  # the material's own start


def test_polish_ports_refuses_bad_counts(material):
    with pytest.raises(InputError, match="ports"):
        P.polish_ports(material, model_for(), OBJS, 0)


def test_polish_port_keys_checked():
    assert memetic.check_table({"ports": 3, "final_ports": 2}) == {"ports": 3, "final_ports": 2}
    for bad, key in (({"ports": 0}, "polish.ports"), ({"final_ports": 1.5}, "polish.final_ports")):
        with pytest.raises(InputError) as err:
            memetic.check_table(bad)
        assert err.value.field == key


def _evolve(tmp_path, toml_text: str, *outs: str) -> None:
    """Run the experiment ``toml_text`` into each of ``outs`` (the same run, to compare)."""
    toml = tmp_path / f"{outs[0]}.toml"
    toml.write_text(toml_text)
    for out in outs:
        assert cli.main(["evolve", str(toml), "--out", str(tmp_path / out), "--quiet"]) == 0


@pytest.mark.subprocess
def test_memetic_port_moves_are_counted_and_reproducible(tmp_path):
    import h5py
    base = ('population = 8\ngenerations = 4\nobjectives = ["nand@10", "nand@20"]\nengine = "linear"\n'
            '[polish]\nevery = 2\ncount = 2\niterations = 10\ngrid = 0\n')
    _evolve(tmp_path, base + "ports = 3\n", "a", "b")
    _evolve(tmp_path, base, "c")
    with h5py.File(tmp_path / "a" / "run.h5") as fa, h5py.File(tmp_path / "b" / "run.h5") as fb, \
            h5py.File(tmp_path / "c" / "run.h5") as fc:
        pe = fa["observables/polish_evaluations/value"][...]
        # the screen and the other pairs' polishes cost more than the member's polish alone
        assert pe[2] > fc["observables/polish_evaluations/value"][...][2] > 0
        np.testing.assert_array_equal(fa["individuals/stiffness"][...], fb["individuals/stiffness"][...])
        np.testing.assert_array_equal(fa["individuals/input1"][...], fb["individuals/input1"][...])
        np.testing.assert_array_equal(pe, fb["observables/polish_evaluations/value"][...])


def test_guarded_polish_accepts_on_error_plus_opening_penalty(material):
    """``guard``: the descents' merit is the worst error plus the predicted opening beyond
    LINEAR_TRUST; the value returned is that merit at the result, never above the start's."""
    from granwork.design.polish import _Problem
    model, rng_k = model_for(), np.random.default_rng(7)
    start = material.with_(stiffness=list(rng_k.uniform(1, 10, material.n)), input1=28, input2=29)
    p = _Problem(start, model, OBJS, None, LinearEngine())
    pen = MS.opening_penalty(p)
    merit0 = float(np.abs(p.targets - p.linear_gains(start.k, False)[0]).max()) + pen(start.k)
    m, evals, v = MS.polish_linear(start, model, OBJS, iterations=30, hops=3, rng=np.random.default_rng(1),
                                   linear_engine=LinearEngine(), guard=True)
    worst = float(np.abs(p.targets - p.linear_gains(m.k, False)[0]).max())
    assert v == pytest.approx(worst + pen(m.k), abs=1e-12) and v <= merit0 and evals > 0
    plain = MS.polish_linear(start, model, OBJS, iterations=30, hops=3, rng=np.random.default_rng(1),
                             linear_engine=LinearEngine())
    assert pen(m.k) <= pen(plain[0].k)  # the unguarded polish opens contacts at least as far


def test_polish_guard_and_search_keys_checked():
    keys = {"guard": True, "search": 4, "search_hops": 0, "search_seconds": 60}
    assert memetic.check_table(keys) == keys | {"search_seconds": 60.0}
    for bad, key in (({"guard": 1}, "polish.guard"), ({"search": -1}, "polish.search"),
                     ({"search_hops": 1.5}, "polish.search_hops"), ({"search_seconds": 0}, "polish.search_seconds")):
        with pytest.raises(InputError) as err:
            memetic.check_table(bad)
        assert err.value.field == key


@pytest.mark.subprocess
def test_port_search_adds_last_generation_children_at_other_pairs(tmp_path):
    import h5py
    _evolve(tmp_path, 'population = 6\ngenerations = 2\nobjectives = ["nand@10", "nand@20"]\nengine = "linear"\n'
                      '[lattice]\nrows = 3\ncols = 4\n[polish]\nevery = 5\niterations = 10\ngrid = 0\n'
                      'search = 2\nsearch_hops = 1\nsearch_seconds = 600\n', "a", "b")
    log = (tmp_path / "a" / "evolve.log").read_text()
    assert "port search of" in log and "3 of 3 pairs polished" in log
    with h5py.File(tmp_path / "a" / "run.h5") as fa, h5py.File(tmp_path / "b" / "run.h5") as fb:
        pe = fa["observables/polish_evaluations/value"][...]
        assert pe[-1] > 0 and pe[-2] == 0  # only the last generation searches (every = 5 polishes none)
        gen = fa["individuals/generation"][...]
        pairs = {(a, b) for a, b, g in zip(fa["individuals/input1"][...], fa["individuals/input2"][...], gen) if g == 2}
        assert len(pairs) >= 3  # the member's pair and the two screened others among the last candidates
        np.testing.assert_array_equal(fa["individuals/stiffness"][...], fb["individuals/stiffness"][...])
