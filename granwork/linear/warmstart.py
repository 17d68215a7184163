"""Start a driven run on the linear steady state instead of at rest.

From rest the transient decays as exp(-B t / 2m): about 20 time units to fall below 1e-4 of the
signal. Starting every free disk on the frequency-domain solution (``granwork.linear.packing``) leaves
only the nonlinear part of the transient, about 1e-3 of the signal at A = 1e-3, so a few time
units of discard suffice.
"""
from __future__ import annotations

import math

import numpy as np

from granwork.linear import packing as linear
from granwork.md import render
from granwork.system.material import Material
from granwork.system.model import Model
from granwork.md.render import Scene, _fill, _num


def initial_states(m: Material, model: Model, positions: np.ndarray, scene: Scene) -> np.ndarray:
    """Per copy of ``scene``: displacement and velocity ``[len(scene), n, 4]`` (dx, dy, vx, vy).

    For the fix viscous schemes the start is the steady state of the discrete recurrence
    (granwork.linear.discrete), with v^0 chosen so that LAMMPS's first step lands on x^1 = Im(u z)
    exactly; then the linearised run is periodic from step 0. For the published scheme it is
    the continuous steady state (x = Im u, v = omega Re u).
    """
    from granwork.linear import discrete
    lat = m.lattice
    pos = np.asarray(positions, dtype=float)
    H = linear.hessian(pos, m.k, lat.diameter, lat.lx, lat.ly, model.mixing, model.contact)
    omegas = sorted({w for _, w in scene})
    exact = model.damping_scheme in discrete.SCHEMES
    u = discrete.responses(m, model, pos, omegas, exact, H)  # [n_omega, 4, n, 2]
    out = np.empty((len(scene), m.n, 4))
    dt = model.timestep(lat)
    mp = render.effective_mass(model, m)
    for c, (case, w) in enumerate(scene):
        uc = u[omegas.index(w), ("00", "01", "10", "11").index(case)]
        x0 = uc.imag
        out[c, :, :2] = x0
        if exact:
            # x^1 = x^0 + dt v^0 + dt^2/(2 m') (F(x^0) - B v^0), F linearised about the relaxed state
            x1 = (uc * complex(math.cos(w * dt), math.sin(w * dt))).imag
            f0 = -(H @ x0.ravel()).reshape(m.n, 2)
            out[c, :, 2:] = (x1 - x0 - dt * dt / (2 * mp) * f0) / (dt * (1 - dt * model.damping / (2 * mp)))
        else:
            out[c, :, 2:] = w * uc.real
    return out


def commands(m: Material, model: Model, positions: np.ndarray, scene: Scene) -> str:
    """``set atom`` lines putting every free disk of every copy on its steady state at t = 0."""
    states = initial_states(m, model, positions, scene)
    ports = {m.source_index, m.input1, m.input2}
    h = render.pitch(m)
    lines = []
    for c in range(len(scene)):
        for i in range(m.n):
            if i in ports:
                continue  # the drive owns them
            dx, dy, vx, vy = states[c, i]
            x, y = positions[i, 0] + dx, positions[i, 1] + c * h + dy
            lines.append(f"set             atom {render.atom_id(m, c, i)} x {_num(x)} y {_num(y)} "
                         f"vx {_num(vx)} vy {_num(vy)}")
    return _fill("warm_start.lmp", set_lines="\n".join(lines))
