"""Rendering: deterministic text, numbers only from the material, the expected LAMMPS commands."""
import re
from pathlib import Path

import pytest

from granwork.commands.render import material_inputs
from granwork.md import render
from granwork.system.drive import full_scene
from granwork.system.material import from_dict
from granwork.system.model import model_for

DATA = Path(__file__).parent / "data"


@pytest.fixture
def material(best_seed1):
    return from_dict(best_seed1)


def test_case_input_matches_the_committed_file(material):
    text = render.files(material, model_for("published"), [10.0])["case_11_w10.lmp"]
    expected = (DATA / "case_11_w10.lmp").read_text()
    assert text == expected  # regenerate with tests/data/README's command after a deliberate change


def test_the_script_has_the_agreed_physics(material):
    text = render.files(material, model_for("published"), [10.0])["case_01_w10.lmp"]
    for needle in ("dimension       2", "pair_style      harmonic/cut", "min_style       fire",
                   "move wiggle", "store/state 1 vx vy", "wall/region", "dump            tracked"):
        assert needle in text
    # 27 distinct stiffnesses -> 27 types and 27*28/2 pair coefficients
    assert len(re.findall(r"^pair_coeff", text, re.M)) == 27 * 28 // 2
    assert "${" not in text and "@{" not in text


def test_series_mixing_and_lj(material):
    d = material.lattice.diameter
    t = render.system(material, model_for("published", mixing="series"), (("00", 10.0),))
    line = [l for l in t.splitlines() if l.startswith("pair_coeff")][-1]
    a = float(line.split()[3])
    top = max(material.stiffness)
    assert a == pytest.approx(top / 2 / (2 * d * d))  # equal disks in series: k/2
    lj = render.system(material, model_for("published", contact="lj"), (("00", 10.0),))
    assert "pair_style      lj/cut" in lj and "lj126" in lj


@pytest.mark.parametrize("contact,mixing", [("harmonic", "published"), ("harmonic", "series"),
                                            ("lj", "published"), ("lj", "series")])
def test_pair_table_is_the_scalar_law_pair_by_pair(material, contact, mixing):
    # the table is computed over all pairs at once; each line must carry the scalar law's bits,
    # since LAMMPS reads the text back exactly
    from granwork.system.contact import pair_stiffness
    model = model_for(contact=contact, mixing=mixing)
    d = material.lattice.diameter
    types = render.Layout.of(material).type_k
    lines = [l.split() for l in render.system(material, model, (("00", 10.0),)).splitlines()
             if l.startswith("pair_coeff")]
    assert len(lines) == len(types) * (len(types) + 1) // 2
    for a, b, eps, *rest in (l[1:] for l in lines):
        kij = pair_stiffness(types[int(a) - 1], types[int(b) - 1], mixing)
        want = kij / (2 * d * d) if contact == "harmonic" else render._wca_eps(kij, model, d)
        assert eps == repr(float(want)) and int(a) <= int(b)
        assert rest == ([repr(d)] if contact == "harmonic" else [repr(d / render.LJ_MIN), repr(d)])


def test_stacked_scene_fits_the_group_limit(material):
    scene = full_scene([10.0, 20.0])
    assert render.group_count(material, model_for(), scene) <= render.MAX_GROUPS
    text = render.system(material, model_for(), scene)
    assert text.count("create_atoms") == 8 * 30


def test_hostile_material_fields_cannot_inject_commands(tmp_path, best_seed1):
    from granwork.errors import InputError
    hostile = [dict(best_seed1, input1="1\nshell rm -rf /"), dict(best_seed1, name="x\nshell touch pwned"),
               dict(best_seed1, stiffness=["5 \n include evil"] + best_seed1["stiffness"][1:])]
    for h in hostile:
        try:
            m = from_dict(h)
        except InputError:
            continue
        text = "\n".join(material_inputs(m, model_for(), [10.0]).values())
        assert "shell" not in text and "include" not in text and "pwned" not in text
