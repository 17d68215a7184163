"""The two wall renderings (one fix wall/region per stiffness class, or one per-atom addforce) are
the same physics: the same relaxed packing and gains to 1e-9, and the per-atom one needs a fixed
number of commands and groups at any size."""
import numpy as np
import pytest

from granwork.bench.speed import random_materials
from granwork.evaluation import evaluate
from granwork.md import render
from granwork.md.engine import LammpsEngine
from granwork.system.drive import full_scene
from granwork.system.material import from_dict
from granwork.system.model import model_for


def _evaluate_with(monkeypatch, grouped: bool, m, model, omegas):
    monkeypatch.setattr(render, "grouped_walls", lambda *a: grouped)
    eng = LammpsEngine()
    try:
        return evaluate(m, model, omegas, eng)
    finally:
        eng.close()
        monkeypatch.undo()


@pytest.mark.parametrize("fidelity", ["published", "accurate"])
def test_per_atom_walls_give_the_grouped_gains_on_5x6(monkeypatch, best_seed1, fidelity):
    m = from_dict(best_seed1)
    model = model_for(fidelity)
    a = _evaluate_with(monkeypatch, True, m, model, [10.0])
    b = _evaluate_with(monkeypatch, False, m, model, [10.0])
    assert a.ok and b.ok, (a.reason, b.reason)
    np.testing.assert_allclose(b.relaxed, a.relaxed, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.gains[10.0], a.gains[10.0], rtol=1e-9, atol=0)


def test_per_atom_walls_give_the_grouped_gains_on_10x10(monkeypatch):
    m = random_materials(1, np.random.default_rng(5), 10, 10)[0]
    model = model_for("accurate")
    a = _evaluate_with(monkeypatch, True, m, model, [10.0, 20.0])
    b = _evaluate_with(monkeypatch, False, m, model, [10.0, 20.0])
    assert a.ok and b.ok, (a.reason, b.reason)
    for w in (10.0, 20.0):
        np.testing.assert_allclose(b.gains[w], a.gains[w], rtol=1e-9, atol=0)


def test_lj_walls_agree_too(monkeypatch, best_seed1):
    m = from_dict(best_seed1)
    model = model_for("accurate", contact="lj")
    a = _evaluate_with(monkeypatch, True, m, model, [10.0])
    b = _evaluate_with(monkeypatch, False, m, model, [10.0])
    assert a.ok and b.ok, (a.reason, b.reason)
    np.testing.assert_allclose(b.gains[10.0], a.gains[10.0], rtol=1e-9, atol=0)


def test_large_scenes_use_one_wall_fix_and_few_commands():
    model = model_for()
    for side in (20, 40):
        m = random_materials(1, np.random.default_rng(side), side, side)[0]
        scene = full_scene([10.0, 20.0])
        classes = len(render.Layout.of(m).wall_classes)
        assert render._other_groups(m, model, scene) + classes > render.MAX_GROUPS  # no room for classes
        assert not render.grouped_walls(m, model, scene)
        assert render.group_count(m, model, scene) <= render.MAX_GROUPS  # one run, no split
        text = render.system(m, model, scene, minimize=False)
        sets = [ln for ln in text.splitlines() if ln.startswith("set ")]
        assert len(sets) == len(render.Layout.of(m).type_k) + len(scene)  # not one per atom
        assert text.count("addforce") == 1 and "wall/region" not in text and "energy" not in text
        assert "energy v_wallpe" in render.system(m, model, scene)  # the minimiser needs it


def test_small_scenes_keep_the_class_fixes(best_seed1):
    m = from_dict(best_seed1)
    assert render.grouped_walls(m, model_for(), full_scene([10.0]))


@pytest.mark.parametrize("contact", ["harmonic", "lj"])
def test_copies_stacked_in_z_give_the_y_stacked_gains(monkeypatch, best_seed1, contact):
    # z-stacked copies between the box's faces (fix wall/harmonic, wall/lj126) are the y-stacked
    # copies between their slabs' faces (fix wall/region over a union): the same law; only the
    # order of the force sums (neighbour lists) and the copies' y round-off differ
    m = from_dict(best_seed1)
    model = model_for("accurate", contact=contact)
    scene = full_scene([10.0])
    assert render.stacked_in_z(m, model, scene) and not render.stacked_in_z(m, model, scene[:1])
    text = render.system(m, model, scene, minimize=False)
    assert "dimension       3" in text and "wall/region" not in text and "union" not in text
    eng = LammpsEngine()
    try:
        a = evaluate(m, model, [10.0], eng)
        monkeypatch.setattr(render, "stacked_in_z", lambda *args: False)
        assert "dimension       2" in render.system(m, model, scene, minimize=False)
        b = evaluate(m, model, [10.0], eng)
    finally:
        eng.close()
        monkeypatch.undo()
    assert a.ok and b.ok, (a.reason, b.reason)
    assert not np.array_equal(a.gains[10.0], b.gains[10.0])  # two runs, not one result kept
    np.testing.assert_allclose(a.gains[10.0], b.gains[10.0], rtol=1e-9, atol=0)


def test_face_walls_give_each_wall_row_disk_its_own_face_and_stiffness(best_seed1):
    # z-stacked: a fix serves a bottom-row class on ylo and a top-row class on yhi; every wall-row
    # disk of every copy is in exactly one fix, whose face on its side carries its own stiffness
    import re
    m = from_dict(best_seed1)
    model = model_for("accurate")
    scene = full_scene([10.0])
    text = render.system(m, model, scene, minimize=False)
    lat = m.lattice
    r = lat.diameter / 2
    groups = {g: [int(a) for a in ids.split()] for g, ids in re.findall(r"group\s+(wall\d+) id (.*)", text)}
    faces = {g: dict((f, float(e)) for f, e in re.findall(r"(ylo|yhi) \S+ (\S+)", rest))
             for g, rest in re.findall(r"fix\s+(wall\d+) \S+ wall/harmonic (.*)", text)}
    assert len(faces) < len(render.Layout.of(m).wall_classes)  # fewer fixes than classes
    seen = []
    for g, ids in groups.items():
        for a in ids:
            i = (a - 1) % m.n
            side = "ylo" if i // lat.cols == 0 else "yhi"
            assert faces[g][side] == m.stiffness[i] / (2 * r * r)
            seen.append(a)
    want = [render.atom_id(m, c, int(i)) for c in range(len(scene)) for i in lat.wall_rows()]
    assert sorted(seen) == sorted(want)


def test_a_wall_row_disk_at_the_other_wall_is_refused(best_seed1):
    from granwork.errors import SimulationFailed
    m = from_dict(best_seed1)
    lat = m.lattice
    pos = lat.positions()
    eng = LammpsEngine()
    eng._check_walls(m, pos, 0.0)  # the lattice itself passes
    bad = pos.copy()
    bad[0, 1] = lat.ly - 0.4 * lat.diameter  # a bottom-row disk within D/2 of the top wall
    with pytest.raises(SimulationFailed, match="other wall"):
        eng._check_walls(m, bad, 0.0)
    shifted = pos.copy()
    shifted[:, 1] += 3.0
    eng._check_walls(m, shifted, 3.0)  # a copy's offset taken off
