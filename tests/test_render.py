"""Rendering: deterministic text, numbers only from the material, the expected LAMMPS commands."""
import re
from pathlib import Path

import pytest

from granwork import render
from granwork.material import from_dict
from granwork.model import model_for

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


def test_stacked_scene_fits_the_group_limit(material):
    scene = render.full_scene([10.0, 20.0])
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
        # render.files takes the model of the run (as the render command passes it): counted in steps
        text = "\n".join(render.files(m, model_for().for_omegas(m.lattice, [10.0]), [10.0]).values())
        assert "shell" not in text and "include" not in text and "pwned" not in text
