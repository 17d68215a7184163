"""The Model's fields are defined once (granwork.system.model.SPECS) and every place derives from them:
command-line options, experiment [model] keys, material files; presets count time units."""
import argparse

import pytest

from granwork import cli
from granwork.commands import evolve as evolve_cmd
from granwork.errors import InputError
from granwork.evolution.experiment import Experiment, builtin, from_dict as experiment
from granwork.system.geometry import Lattice
from granwork.system.model import DEFAULT_FIDELITY, FIDELITIES, SPECS, Model, model_for, option, validate

LATTICE = Lattice(5, 6)


def parser_options(command: str) -> set[str]:
    sub = next(a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return {s for a in sub.choices[command]._actions for s in a.option_strings}


@pytest.mark.parametrize("command", ["evaluate", "render", "response", "robustness", "modes", "evolve"])
def test_every_model_field_has_its_option(command):
    assert {option(k) for k in SPECS} <= parser_options(command)


def test_every_experiment_key_has_an_option():
    from granwork.evolution import experiment as e
    opts = parser_options("evolve")
    top = {k for k in e._TOP_KEYS if k not in ("lattice", "evolve", "model", "selection", "polish")}
    assert {option(k) for k in top | set(e._LATTICE_KEYS) | set(SPECS)} <= opts
    assert {"--omega-range", "--omega-sigma", "--phase-sigma", "--evolve"} <= opts  # [evolve]; genes via --evolve
    assert {"--selection" + option(k)[1:] for k in e._SELECTION_KEYS} <= opts
    from granwork.evolution.memetic import DEFAULTS
    assert {"--polish" + option(k)[1:] for k in DEFAULTS} <= opts


def test_evolve_options_reach_the_experiment():
    p = argparse.ArgumentParser()
    sub = p.add_subparsers()
    evolve_cmd.add_parser(sub)
    args = p.parse_args(["evolve", str(builtin("single_nand")), "--warm-start", "--damping-scheme", "second-order",
                         "--min-periods", "1.5", "--rounding", "none", "--selection-fitness", "unrounded",
                         "--selection-fill", "objectives", "--omega-sigma", "0.5", "--description", "x",
                         "--settle", "3", "--record", "2"])
    exp = evolve_cmd._experiment(args)
    model = exp.model_settings()
    assert exp.fidelity == "published"  # the paper's file says so
    assert (model.warm_start, model.min_periods, model.rounding) == (True, 1.5, None)
    assert (model.steps, model.discard, model.settle, model.record) == (None, None, 3.0, 2.0)
    assert exp.selection == {"fitness": "unrounded", "fill": "objectives"}
    assert exp.evolve["omega_sigma"] == 0.5 and exp.description == "x"
    with pytest.raises(SystemExit):
        p.parse_args(["evolve", "--min-periods", "-1"])


def test_toml_model_keys_checked_by_the_same_specs():
    exp = experiment({"model": {"warm_start": True, "damping_scheme": "second-order", "linear_correction": True,
                                "min_periods": 2.0, "rounding": "none", "fire_ftol": 1e-12}})
    m = exp.model_settings()
    assert (m.warm_start, m.linear_correction, m.min_periods, m.rounding, m.fire_ftol) == (True, True, 2.0, None, 1e-12)
    for bad, field in [({"min_periods": -1.0}, "model.min_periods"), ({"warm_start": "yes"}, "model.warm_start"),
                       ({"steps": 99}, "model.steps"), ({"discard": 1.0}, "model.discard"),
                       ({"rounding": 13}, "model.rounding"), ({"colour": 1}, "model.colour"),
                       ({"settle": 3.0}, "model.settle")]:  # the default preset counts time: settle + steps
        d = {"model": bad | ({"steps": 3000} if "settle" in bad else {})}
        with pytest.raises(InputError) as err:
            experiment(d)
        assert err.value.field == field, (bad, err.value)


def test_one_default_fidelity():
    assert Experiment().fidelity == DEFAULT_FIDELITY == "accurate"
    assert experiment({}).model_settings() == model_for()
    for name in ("single_nand", "polycomputation"):
        text = builtin(name).read_text()
        assert 'fidelity = "published"' in text
    assert Model() == model_for("published")  # the dataclass defaults are the published simulator


def test_presets_in_time_units_keep_their_step_counts_on_the_5x6_lattice():
    published = model_for("published").resolve(LATTICE)
    assert (published.steps, published.record_start()) == (10_000, 5000)
    accurate = model_for("accurate")
    assert (accurate.settle, accurate.record, accurate.steps) == (4.0, 2.0, None)
    r = accurate.resolve(LATTICE)
    assert (r.steps, r.record_start(), r.discard) == (2275, 1516, 1516 / 2275)
    # converged = granwork.bench.accuracy's truth: round(40/dt) + 1 samples, the first round(28/dt) dropped
    dt = LATTICE.diameter / 640
    c = model_for("converged").resolve(LATTICE)
    assert (c.steps, c.record_start()) == (round(40 / dt) + 1, round(28 / dt))
    # on another lattice the durations, not the counts, stay
    big = Lattice(8, 10)
    rb = accurate.resolve(big)
    dtb = big.diameter / 40
    assert rb.record_start() == round(4 / dtb) and rb.steps == round(6 / dtb) + 1
    assert model_for("published").resolve(big).steps == 10_000


def test_steps_and_durations_exclude_each_other():
    m = model_for("accurate", steps=3000)  # --steps on a preset in time units: steps, same split
    assert (m.steps, m.settle, m.record, m.discard) == (3000, None, None, 4.0 / 6.0)
    m = model_for("published", settle=3.0, record=1.5)
    assert (m.steps, m.discard) == (None, None) and m.resolve(LATTICE).steps == round(4.5 / (LATTICE.diameter / 40)) + 1
    for kw, field in [(dict(steps=3000, settle=2.0), "settle"), (dict(discard=0.3), "discard"),
                      (dict(fidelity="published", record=2.0), "settle")]:
        fidelity = kw.pop("fidelity", "accurate")
        with pytest.raises(InputError) as err:
            model_for(fidelity, **kw)
        assert err.value.field == field


def test_validate_applies_every_spec_to_a_model_built_in_code():
    from dataclasses import replace
    for key, value in [("min_periods", -1.0), ("warm_start", 1), ("contact", "hertz"), ("rounding", 2.5)]:
        with pytest.raises(InputError) as err:
            validate(replace(model_for(), **{key: value}), LATTICE, [10.0])
        assert err.value.field == option(key)
    with pytest.raises(InputError) as err:  # 1 time unit per step: the stability limit, not the count
        validate(model_for(dt=1.0), LATTICE, [10.0])
    assert err.value.field == "--dt"
    with pytest.raises(InputError) as err:
        # 0.1 time units recorded (39 samples at D/40) hold no period of omega 10
        validate(model_for(record=0.1, min_periods=0.0), LATTICE, [10.0])
    assert err.value.field == "--omega"
    validate(model_for(record=0.1), LATTICE, [10.0])  # min_periods = 2 lengthens the window: valid


def test_specs_cover_exactly_the_fields():
    from dataclasses import fields
    assert list(SPECS) == [f.name for f in fields(Model)]
    assert set(FIDELITIES) == {"published", "accurate", "adaptive", "converged"}
