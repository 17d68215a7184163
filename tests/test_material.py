"""Material files: every kind of bad input gets a one-line error naming the field."""
import json
import math

import pytest
from hypothesis import given, strategies as st

from granwork.errors import InputError
from granwork.system.material import from_dict, load_materials, materials_from_json, parse_json_text

GOOD = {"stiffness": [5.0] * 30, "input1": 0, "input2": 16}


def bad(**changes):
    d = dict(GOOD)
    d.update(changes)
    return {k: v for k, v in d.items() if v is not ...}


@pytest.mark.parametrize("d, field", [
    (bad(stiffness=[5.0] * 29), "stiffness"),
    (bad(stiffness=[5.0] * 31), "stiffness"),
    (bad(stiffness="5"), "stiffness"),
    (bad(stiffness=[5.0] * 29 + [0.5]), "stiffness[29]"),
    (bad(stiffness=[5.0] * 29 + [10.01]), "stiffness[29]"),
    (bad(stiffness=[5.0] * 29 + ["7"]), "stiffness[29]"),
    (bad(stiffness=[True] + [5.0] * 29), "stiffness[0]"),
    (bad(stiffness=[None] + [5.0] * 29), "stiffness[0]"),
    (bad(input1=3), "input1"),  # the source
    (bad(input2=27), "input2"),  # the output
    (bad(input2=0), "input2"),  # equal to input1
    (bad(input1=30), "input1"),
    (bad(input1=-1), "input1"),
    (bad(input1=1.0), "input1"),
    (bad(input1=True), "input1"),
    (bad(input1="1"), "input1"),
    (bad(input1=...), "input1"),
    (bad(stiffnes=[1]), "stiffnes"),  # typo: unknown key
    (bad(rows=10), "stiffness"),  # 10 x 6 needs 60 values
    (bad(rows=1), "rows"),
    (bad(cols=2.5), "cols"),
    (bad(cols=2), "cols"),  # narrower than the minimum image: LAMMPS would count both images
    (bad(source=27), "output"),
    (bad(output=16), "input2"),
    (bad(omega=0), "omega"),
    (bad(omega=-3), "omega"),
    (bad(phase="pi"), "phase"),
])
def test_bad_material_names_the_field(d, field):
    with pytest.raises(InputError) as err:
        from_dict(d)
    assert err.value.field == field
    assert "\n" not in str(err.value)


def test_nan_and_infinity_are_refused_at_parse():
    for token in ("NaN", "Infinity", "-Infinity"):
        text = json.dumps(GOOD).replace("5.0", token, 1)
        with pytest.raises(InputError):
            materials_from_json(parse_json_text(text, "m.json"))


def test_files(tmp_path):
    for content, expect in [("", "empty"), ("{", "not valid JSON"), ("\x00\xff\xfe", "UTF-8"), ("[1, 2]", "JSON object")]:
        p = tmp_path / "m.json"
        p.write_bytes(content.encode("latin-1"))
        with pytest.raises(InputError, match=expect):
            load_materials(p)
    with pytest.raises(InputError, match="no such file"):
        load_materials(tmp_path / "missing.json")
    with pytest.raises(InputError, match="folder"):
        load_materials(tmp_path)


def test_batch_errors_name_the_entry(tmp_path):
    p = tmp_path / "b.json"
    p.write_text(json.dumps({"materials": [GOOD, bad(input1=3)]}))
    with pytest.raises(InputError) as err:
        load_materials(p)
    assert err.value.field == "materials[1].input1"
    p.write_text(json.dumps({"materials": []}))
    with pytest.raises(InputError, match="non-empty"):
        load_materials(p)


def test_reference_files_load_with_their_metadata():
    from conftest import DATA
    for name in ("single_nand_seed1.json", "single_nand_seed2.json", "reference_gains.json"):
        mats, batch = load_materials(DATA / name)
        assert batch and len(mats) >= 10


def test_round_trip_and_defaults():
    m = from_dict(GOOD)
    assert (m.rows, m.cols, m.source_index, m.output_index) == (5, 6, 3, 27)
    assert from_dict(m.to_dict()) == m
    big = from_dict({"stiffness": [2.0] * 100, "input1": 1, "input2": 2, "rows": 10, "cols": 10})
    assert big.source_index == 5 and big.output_index == 95
    assert from_dict(big.to_dict()) == big


@given(st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-5, 20),
                          st.booleans(), st.none(), st.text(max_size=3)), min_size=30, max_size=30))
def test_stiffness_validator_accepts_exactly_finite_numbers_in_range(values):
    d = dict(GOOD, stiffness=values)
    ok = all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and 1 <= v <= 10
             for v in values)
    if ok:
        assert from_dict(d).stiffness == tuple(float(v) for v in values)
    else:
        with pytest.raises(InputError):
            from_dict(d)


@given(st.integers(-3, 33), st.integers(-3, 33))
def test_port_validator(i, j):
    d = dict(GOOD, input1=i, input2=j)
    ok = 0 <= i < 30 and 0 <= j < 30 and i != j and not {i, j} & {3, 27}
    if ok:
        assert from_dict(d).input1 == i
    else:
        with pytest.raises(InputError):
            from_dict(d)
