"""How a material was scored, carried in its file so that it re-evaluates to what was recorded.

A material file may hold, besides the material itself (granwork.system.material)::

    "model": {"fidelity": "published", "engine": "lammps",       # both optional
              "contact": "harmonic", ..., "min_periods": 0.0},   # any granwork.system.model.Model fields
    "objectives": {"nand@10": 0.12, "nand@20": 0.31}             # label -> recorded value (or null),
                                                                 # or a list of labels

The model is the preset ``fidelity`` (default ``DEFAULT_FIDELITY``) with the fields given; a
file written by granwork (``granwork summary --best/--front``) gives every field, so the preset
only names where they came from. ``engine`` is the engine that scored the material. The
objectives say at which frequencies it was scored (all of them in one evaluation, as the run
did) and what it scored. Every key and value is checked; a bad one is an InputError naming it
(``model.steps``, ``materials[2].objectives``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from granwork.errors import InputError
from granwork.system.model import DEFAULT_FIDELITY, FIDELITIES, SPECS, Model, apply, preset
from granwork.measure.objectives import Objective, parse_objective

ENGINES = ("lammps", "linear")
RECORD_KEYS = ("fidelity", "engine")


@dataclass(frozen=True)
class Scoring:
    model: Model | None = None  # None: the file gives no model
    fidelity: str | None = None
    engine: str | None = None
    objectives: tuple[Objective, ...] = ()
    recorded: dict = field(default_factory=dict)  # objective label -> recorded value (None: not known)

    def omegas(self, material_omega: float | None, model_omega: float) -> list[float]:
        """The frequencies the objectives are measured at, in first-use order (as the run did)."""
        out: list[float] = []
        for o in self.objectives:
            w = o.drive(material_omega, model_omega)
            if w not in out:
                out.append(w)
        return out

    def to_dict(self) -> dict:
        d = {}
        if self.model is not None:
            head = {k: v for k, v in (("fidelity", self.fidelity), ("engine", self.engine)) if v is not None}
            d["model"] = head | self.model.to_dict()
        if self.objectives:
            d["objectives"] = {o.label: self.recorded.get(o.label) for o in self.objectives}
        return d


def model_record(model: Model, fidelity: str | None, engine: str | None) -> dict:
    """The ``"model"`` object of a material file: the preset's name, the engine, every field."""
    return Scoring(model, fidelity, engine).to_dict()["model"]


def parse_model(d, where: str = "") -> tuple[Model, str | None, str | None]:
    """A material file's ``"model"`` object -> (model, fidelity, engine); InputError naming the key."""
    here = f"{where}model"
    if not isinstance(d, dict):
        raise InputError(here, "must be an object of granwork.system.model.Model fields (plus fidelity, engine)")
    unknown = sorted(set(d) - set(SPECS) - set(RECORD_KEYS))
    if unknown:
        raise InputError(f"{here}.{unknown[0]}", f"unknown key (allowed: {', '.join(RECORD_KEYS + tuple(SPECS))})")
    fidelity = d.get("fidelity")
    if fidelity is not None and (not isinstance(fidelity, str) or fidelity not in FIDELITIES):
        raise InputError(f"{here}.fidelity", f"must be one of {', '.join(FIDELITIES)}, got {fidelity!r}")
    engine = d.get("engine")
    if engine is not None and (not isinstance(engine, str) or engine not in ENGINES):
        raise InputError(f"{here}.engine", f"must be one of {', '.join(ENGINES)}, got {engine!r}")
    fields = {k: v for k, v in d.items() if k in SPECS}
    if "warm_start" in fields and "orbit_start" not in fields:
        # a full record written before orbit_start existed: its runs started on the linear state
        fields["orbit_start"] = "off"
    model = apply(preset(fidelity or DEFAULT_FIDELITY), fields, lambda key: f"{here}.{key}")
    return model, fidelity, engine


def parse_objectives(d, where: str = "") -> tuple[tuple[Objective, ...], dict]:
    """A material file's ``"objectives"`` -> (objectives, recorded values by label)."""
    here = f"{where}objectives"
    if isinstance(d, list):
        items = [(label, None) for label in d]
    elif isinstance(d, dict):
        items = list(d.items())
    else:
        raise InputError(here, "must be an object {\"GATE@OMEGA\": recorded value or null} or a list of labels")
    if not items:
        raise InputError(here, "must name at least one objective (e.g. nand@10)")
    objectives, recorded = [], {}
    for label, value in items:
        if not isinstance(label, str):
            raise InputError(here, f"{label!r} is not a GATE@OMEGA label (e.g. nand@10)")
        o = parse_objective(label, here)
        if o in objectives:
            raise InputError(here, f"{o.label} is listed twice")
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                  or not math.isfinite(float(value))):
            raise InputError(f"{here}.{label}", f"must be a finite number or null, got {value!r}")
        objectives.append(o)
        recorded[o.label] = None if value is None else float(value)
    return tuple(objectives), recorded


def parse(d: dict, where: str = "") -> Scoring | None:
    """The scoring record of a material dictionary, or None when it carries neither key."""
    if "model" not in d and "objectives" not in d:
        return None
    model = fidelity = engine = None
    if "model" in d:
        model, fidelity, engine = parse_model(d["model"], where)
    objectives, recorded = (), {}
    if "objectives" in d:
        objectives, recorded = parse_objectives(d["objectives"], where)
    return Scoring(model, fidelity, engine, objectives, recorded)
