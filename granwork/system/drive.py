"""The drive: which ports move in each input case, and how.

Driving is kinematic: a moving port's x is ``x_relaxed + a * sin(omega t + phi)`` (y held), with
``a = A`` for the source and for an input carrying a 1; an input carrying a 0 is held at its
relaxed place. Input 2 carries the phase ``phi`` (0 unless evolved or set), the source and input 1
have none. t = n dt at step n, the run starting at t = 0.

A *scene* is the list of drives simulated together, one per copy of the packing (the LAMMPS
engine stacks the copies in one run; the linear engine solves them as right-hand sides). An item
is ``(case, omega)`` or a ``Drive`` that adds further frequencies (the simultaneous drive of
polycomputation) or noise on the ports (the robustness analysis).
"""
from __future__ import annotations

import numpy as np

CASES = ("00", "01", "10", "11")  # (input1 bit, input2 bit), the published case order

Scene = tuple  # ((case, omega) or Drive, ...): copy r runs scene[r]


def case_amplitudes(case: str, amplitude: float) -> tuple[float, float]:
    """Drive amplitudes of (input1, input2) in ``case``: ``amplitude`` for a 1, 0 for a 0."""
    return (amplitude if case[0] == "1" else 0.0, amplitude if case[1] == "1" else 0.0)


def full_scene(omegas) -> Scene:
    """Every input case at every omega, omega-major: the scene of one evaluation."""
    return tuple((c, float(w)) for w in omegas for c in CASES)


class Drive(tuple):
    """One copy of a scene with extras to its drive; unpacks as ``(case, omega)`` like a plain item.

    ``extra_omegas``: further angular frequencies added to the drive of the source and of the
    inputs carrying a 1, each with the same amplitude: x = x_relaxed + a*sum_j sin(w_j*t + phase).
    ``noise``: {particle index: array [steps]} added to that port's prescribed x at every step
    (step n gets ``noise[n]``; step 0 is the relaxed place, as for the sine). Only the source and
    inputs carrying a 1 take noise; a held input stays held.
    """

    def __new__(cls, case: str, omega: float, extra_omegas=(), noise=None):
        self = super().__new__(cls, (case, float(omega)))
        self.extra_omegas = tuple(float(w) for w in extra_omegas)
        self.noise = {int(p): np.asarray(v, dtype=float) for p, v in (noise or {}).items()}
        return self


def extras(item) -> tuple[tuple[float, ...], dict]:
    """(extra omegas, noise) of a scene item (empty for a plain ``(case, omega)``)."""
    if type(item) is tuple:  # a plain item: no attribute lookups (they fail, slowly, a dozen times per evaluation)
        return (), {}
    return getattr(item, "extra_omegas", ()), getattr(item, "noise", None) or {}


def drive_omegas(item) -> tuple[float, ...]:
    """Every angular frequency in the drive of a scene item."""
    if type(item) is tuple:
        return (float(item[1]),)
    return (float(item[1]),) + extras(item)[0]


def scene_omegas(scene: Scene) -> list[float]:
    """The sorted distinct frequencies driven anywhere in ``scene``."""
    return sorted({w for item in scene for w in drive_omegas(item)})


def port_phases(phase: float) -> np.ndarray:
    """Phase of (source, input1, input2): only input 2 carries one."""
    return np.array([0.0, 0.0, phase])


def port_amplitudes(case: str, amplitude: float) -> np.ndarray:
    """Drive amplitudes ``[3]`` of (source, input1, input2) in ``case``."""
    return np.array([amplitude, *case_amplitudes(case, amplitude)])


def port_signals(index, x_relaxed, item, amplitude: float, phase: float, dt: float,
                 start: int, stop: int) -> np.ndarray:
    """Prescribed x ``[3, stop-start]`` of (source, input1, input2) at steps start..stop-1.

    index: their particle indices ``[3]``; x_relaxed: their relaxed x ``[3]``. Every frequency of
    the item's drive is summed and its noise added, as the engines apply them.
    """
    case = item[0]
    t = dt * np.arange(start, stop)
    amp = port_amplitudes(case, amplitude)
    ph = port_phases(phase)[:, None]
    x = np.asarray(x_relaxed, float)[:, None] + amp[:, None] * sum(np.sin(w * t + ph) for w in drive_omegas(item))
    noise = extras(item)[1]
    for j, p in enumerate(index):
        if amp[j] and int(p) in noise:
            x[j] += noise[int(p)][start:stop]
    return x
