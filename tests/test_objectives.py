"""GATE@OMEGA objectives: parsing, refusals and scoring from gains."""
import numpy as np
import pytest

from granwork.errors import InputError
from granwork.measure.objectives import Objective, drive_frequencies, parse_objectives, resolve, score
from granwork.measure.score import WORST


def test_parse_lists_and_strings():
    assert parse_objectives("nand@10,nand@20") == (Objective("nand", 10.0), Objective("nand", 20.0))
    assert parse_objectives(["XOR@12.5", " and @ 3 "]) == (Objective("xor", 12.5), Objective("and", 3.0))
    assert parse_objectives("nor") == (Objective("nor", None),)
    assert [o.label for o in parse_objectives("nand@10,xnor@omega")] == ["nand@10", "xnor@omega"]


@pytest.mark.parametrize("text, fragment", [
    ("nandd@10", "gate must be one of"),
    ("nand@ten", "must be a number"),
    ("nand@-5", "> 0"),
    ("nand@0", "> 0"),
    ("nand@inf", "finite"),
    ("nand@10,nand@10", "listed twice"),
    ("nand@10,,nand@20", "not a GATE@OMEGA"),
    ("", "not a GATE@OMEGA"),
])
def test_parse_errors_name_the_field(text, fragment):
    with pytest.raises(InputError) as err:
        parse_objectives(text, "--objectives")
    assert err.value.field == "--objectives" and fragment in str(err.value)


def test_parse_refuses_other_types():
    with pytest.raises(InputError):
        parse_objectives(10)
    with pytest.raises(InputError):
        parse_objectives([])


def test_resolve_and_drive_frequencies():
    objs = parse_objectives("nand,and@20")
    assert resolve(objs, False, 10.0) == (Objective("nand", 10.0), Objective("and", 20.0))
    assert resolve(objs, True, 10.0) == objs
    assert drive_frequencies(objs, 7.5, 10.0) == [7.5, 20.0]
    assert drive_frequencies(parse_objectives("nand@10,xor@10"), None, 10.0) == [10.0]


def test_score_published_fitness_per_gate():
    g10 = np.array([1.0355, 1.1536, 0.8584, 0.1533])
    g20 = np.array([0.02, 0.97, 1.01, 0.04])
    objs = parse_objectives("nand@10,xor@20,and@10")
    values, gains = score(objs, {10.0: g10, 20.0: g20}, None, 10.0, 2)
    assert values.tolist() == [0.15, 0.04, 1.15]
    assert np.array_equal(gains[1], g20)


def test_score_failure_is_worst():
    values, gains = score(parse_objectives("nand@10,nand@20"), None, None, 10.0, 2)
    assert values.tolist() == [WORST, WORST] and np.all(np.isnan(gains))
