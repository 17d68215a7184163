"""Objectives of an evolution: ``GATE@OMEGA`` specs, parsed, validated and scored from gains.

An objective is the published fitness of one logic gate at one drive frequency,
``F = max_ab |t_ab - G_ab|`` on gains rounded as the model says (``score.gate_fitness``), to be
minimised. ``nand@10`` is the single-NAND experiment; ``nand@10,nand@20`` the paper's
polycomputation (each frequency its own set of four runs). A spec without ``@OMEGA`` (``nand``)
is scored at the individual's drive frequency: the evolved ``omega`` when the genome carries one,
else the model's ``omega``.

Age is not an objective here: AFPO adds it (``afpo``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from granwork.errors import InputError
from granwork.measure.score import GATES, WORST, gate_fitness

DEFAULT_OBJECTIVES = ("nand@10",)


@dataclass(frozen=True)
class Objective:
    gate: str
    omega: float | None  # None: the individual's drive frequency (evolved omega)

    @property
    def label(self) -> str:
        return f"{self.gate}@{'omega' if self.omega is None else format(self.omega, 'g')}"

    def drive(self, material_omega: float | None, model_omega: float) -> float:
        """The frequency this objective is measured at for one individual."""
        if self.omega is not None:
            return self.omega
        return material_omega if material_omega is not None else model_omega


def parse_objective(text: str, field: str = "objectives") -> Objective:
    spec = text.strip().lower()
    gate, sep, omega_text = spec.partition("@")
    gate = gate.strip()
    if gate not in GATES:
        raise InputError(field, f"{text!r}: the gate must be one of {', '.join(GATES)} (as in nand@10)")
    if not sep:
        return Objective(gate, None)
    omega_text = omega_text.strip()
    if omega_text == "omega":
        return Objective(gate, None)
    try:
        omega = float(omega_text)
    except ValueError:
        raise InputError(field, f"{text!r}: the frequency after '@' must be a number > 0 (as in nand@10)") from None
    if not math.isfinite(omega) or omega <= 0:
        raise InputError(field, f"{text!r}: the frequency after '@' must be a finite number > 0")
    return Objective(gate, omega)


def parse_objectives(specs, field: str = "objectives") -> tuple[Objective, ...]:
    """A comma-separated string or a list of specs -> objectives; duplicates and emptiness refused."""
    if isinstance(specs, str):
        items = [s for s in specs.split(",")]
    elif isinstance(specs, (list, tuple)):
        items = list(specs)
    else:
        raise InputError(field, "must be a list of GATE@OMEGA strings, e.g. [\"nand@10\", \"nand@20\"]")
    if not items:
        raise InputError(field, "needs at least one GATE@OMEGA, e.g. nand@10")
    out = []
    for item in items:
        if not isinstance(item, str) or not item.strip():
            raise InputError(field, f"{item!r} is not a GATE@OMEGA string (e.g. nand@10)")
        obj = parse_objective(item, field)
        if obj in out:
            raise InputError(field, f"{obj.label} is listed twice")
        out.append(obj)
    return tuple(out)


def resolve(objectives: tuple[Objective, ...], evolve_omega: bool, model_omega: float) -> tuple[Objective, ...]:
    """Fix the frequency of ``GATE`` specs to the model's omega when omega is not evolved."""
    if evolve_omega:
        return objectives
    return tuple(Objective(o.gate, model_omega) if o.omega is None else o for o in objectives)


def drive_frequencies(objectives, material_omega: float | None, model_omega: float) -> list[float]:
    """The distinct frequencies one individual must be simulated at, in first-use order."""
    out: list[float] = []
    for o in objectives:
        w = o.drive(material_omega, model_omega)
        if w not in out:
            out.append(w)
    return out


def score(objectives, gains_by_omega: dict[float, np.ndarray] | None, material_omega: float | None,
          model_omega: float, decimals: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Objective values ``[k]`` and the gains each was computed from ``[k, 4]``.

    ``gains_by_omega`` None (a failed evaluation) gives ``WORST`` values and NaN gains.
    """
    k = len(objectives)
    values = np.full(k, WORST)
    gains = np.full((k, 4), np.nan)
    if gains_by_omega is None:
        return values, gains
    for j, o in enumerate(objectives):
        g = np.asarray(gains_by_omega[o.drive(material_omega, model_omega)], dtype=float)
        gains[j] = g
        values[j] = gate_fitness(g, o.gate, decimals)
    return values, gains


def score_many(objectives, gains_by_omega: list, material_omegas: list, model_omega: float,
               decimals: int | None) -> tuple[np.ndarray, np.ndarray]:
    """``score`` of p individuals at once: objective values ``[p, k]`` and gains ``[p, k, 4]``.

    ``gains_by_omega`` ``[p]`` of ``{omega: [4]}`` or None (failed), ``material_omegas`` ``[p]``
    (None: not evolved). The same numbers as ``score`` row by row: numpy rounds the gains
    elementwise, and the fitness is rounded by Python's ``round`` as ``gate_fitness`` does.
    """
    p, k = len(gains_by_omega), len(objectives)
    values = np.full((p, k), WORST)
    gains = np.full((p, k, 4), np.nan)
    ok = np.array([g is not None for g in gains_by_omega], dtype=bool).reshape(p)
    rows = [[g[o.drive(w, model_omega)] for o in objectives]
            for g, w in zip(gains_by_omega, material_omegas) if g is not None]
    if not rows:
        return values, gains
    good = np.array(rows, dtype=float).reshape(len(rows), k, 4)
    gains[ok] = good
    g = good if decimals is None else np.round(good, decimals)
    truth = np.array([GATES[o.gate] for o in objectives], dtype=float)  # [k, 4]
    f = np.max(np.abs(truth - g), axis=2)  # [q, k]
    if decimals is not None:
        f = np.array([round(v, decimals) for v in f.ravel().tolist()]).reshape(f.shape)
    values[ok] = np.where(np.all(np.isfinite(g), axis=2), f, WORST)
    return values, gains
