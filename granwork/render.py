"""Material + model -> LAMMPS input text, from the files in ``lammps_templates/``.

Rendering fills numbers and fixed identifiers only: every substituted value is produced here
from validated numbers (``_num`` / ``int``), so no field of a material file can place a LAMMPS
command in an input. Templates use ``@{name}`` placeholders because LAMMPS itself owns ``$``.
"""
from __future__ import annotations

import math
import os
import string
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from . import __version__
from .geometry import Lattice
from .material import Material
from .model import Model
from .score import CASES

TEMPLATE_DIR = Path(os.environ.get("GRANWORK_TEMPLATES", Path(__file__).resolve().parent.parent / "lammps_templates"))
MAX_GROUPS = 32  # LAMMPS's limit, "all" included
SYSTEM_GROUPS = 6  # all, source, input1, input2, ports, mobile
SPARE_GROUPS = 2  # "tracked" for dumps, and one for the user
LJ_MIN = 2 ** (1 / 6)


class _Template(string.Template):
    delimiter = "@"


@lru_cache(maxsize=None)
def _template(name: str) -> _Template:
    return _Template((TEMPLATE_DIR / name).read_text())


def _fill(name: str, **values) -> str:
    return _template(name).substitute(**values)


def _num(v: float) -> str:
    """A float as LAMMPS reads it back bit for bit."""
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"non-finite number {v!r} reached the renderer")
    return repr(v)


def pair_stiffness(ki: float, kj: float, mixing: str) -> float:
    """Contact stiffness k_ij: the series value, except k_i itself for equal disks when published."""
    if mixing == "published" and ki == kj:
        return ki
    return ki * kj / (ki + kj)


@dataclass(frozen=True)
class Layout:
    """Atom types and wall classes of a material: type t holds stiffness ``type_k[t-1]``."""
    type_k: tuple[float, ...]
    atom_type: tuple[int, ...]
    wall_classes: tuple[tuple[float, tuple[int, ...]], ...]  # (k, particle indices) per wall fix

    @classmethod
    def of(cls, m: Material) -> "Layout":
        type_k = tuple(sorted(set(m.stiffness)))
        index = {k: i + 1 for i, k in enumerate(type_k)}
        wall = m.lattice.wall_rows()
        classes = tuple((k, tuple(int(i) for i in wall if m.stiffness[i] == k))
                        for k in sorted(set(m.stiffness[i] for i in wall)))
        return cls(type_k, tuple(index[k] for k in m.stiffness), classes)

    @property
    def grouped_walls(self) -> bool:
        return len(self.wall_classes) <= MAX_GROUPS - SYSTEM_GROUPS - SPARE_GROUPS


def _ids(indices) -> str:
    return " ".join(str(int(i) + 1) for i in indices)


def _header(m: Material, model: Model, what: str) -> str:
    lines = [f"# {what}",
             f"# Rendered by granwork {__version__}; runs unchanged with: lmp -in <this file>",
             "# material: " + " ".join(f"{k}={v}" for k, v in m.to_dict().items() if k != "stiffness"),
             "# stiffness: " + " ".join(f"{k:g}" for k in m.stiffness),
             "# model: " + " ".join(f"{k}={v}" for k, v in model.to_dict().items()),
             ""]
    return "\n".join(lines)


def _walls(m: Material, model: Model, layout: Layout) -> str:
    lat = m.lattice
    r = lat.diameter / 2
    lines = []
    if layout.grouped_walls:
        for j, (k, members) in enumerate(layout.wall_classes, start=1):
            lines.append(f"group           wall{j} id {_ids(members)}")
            if model.contact == "harmonic":
                eps, sig = k / (2 * r * r), 0.0
                style = "wall/harmonic"
            else:
                eps, sig = k / 72.0, r / LJ_MIN
                style = "wall/lj126"
            face = f"{_num(eps)} {_num(sig)} {_num(r)}"
            lines.append(f"fix             wall{j} wall{j} {style} ylo EDGE {face} yhi EDGE {face}")
            lines.append(f"fix_modify      wall{j} energy yes")
        return "\n".join(lines)
    # Too many stiffness classes for one group each: one per-atom expression instead (slower).
    if model.contact != "harmonic":
        raise ValueError("the lj contact law needs at most "
                         f"{MAX_GROUPS - SYSTEM_GROUPS - SPARE_GROUPS} stiffness classes in the wall rows")
    wall = lat.wall_rows()
    lines.append("fix             stiff all property/atom d_stiff")
    lines += [f"set             atom {int(i) + 1} d_stiff {_num(m.stiffness[i])}" for i in wall]
    lines.append(f"group           wallrows id {_ids(wall)}")
    R, top = _num(r), _num(lat.ly - r)
    ly = _num(lat.ly)
    lines.append(f"variable        wallfy atom d_stiff/{R}*((y<{R})*(1-y/{R})-(y>{top})*(1-({ly}-y)/{R}))")
    lines.append(f"variable        wallpe atom 0.5*d_stiff*((y<{R})*(1-y/{R})^2+(y>{top})*(1-({ly}-y)/{R})^2)")
    lines.append("fix             walls wallrows addforce 0.0 v_wallfy 0.0 energy v_wallpe")
    lines.append("fix_modify      walls energy yes")
    return "\n".join(lines)


def system(m: Material, model: Model) -> str:
    lat = m.lattice
    layout = Layout.of(m)
    d = lat.diameter
    pos = lat.positions()
    atoms = "\n".join(f"create_atoms    {t} single {_num(x)} {_num(y)} 0.0 remap yes"
                      for t, (x, y) in zip(layout.atom_type, pos))
    coeffs = []
    for a, ka in enumerate(layout.type_k, start=1):
        for b, kb in enumerate(layout.type_k, start=1):
            if b < a:
                continue
            kij = pair_stiffness(ka, kb, model.mixing)
            if model.contact == "harmonic":
                coeffs.append(f"pair_coeff      {a} {b} {_num(kij / (2 * d * d))} {_num(d)}")
            else:
                coeffs.append(f"pair_coeff      {a} {b} {_num(kij / 72.0)} {_num(d / LJ_MIN)} {_num(d)}")
    if model.contact == "harmonic":
        pair_style, pair_modify = "harmonic/cut", ""
        comment = "E = k_ij/(2 D^2) (D - r)^2 for r < D, i.e. 1/2 k_ij (1 - r/D)^2"
    else:
        pair_style, pair_modify = f"lj/cut {_num(d)}", "pair_modify     shift yes"
        comment = ("WCA, epsilon = k_ij/72 and sigma = D/2^(1/6) so that it is cut at its minimum r = D "
                   "with the harmonic curvature k_ij/D^2 there")
    return _fill("system.lmp", rows=lat.rows, cols=lat.cols, diameter=_num(d), lx=_num(lat.lx), ly=_num(lat.ly),
                 ntypes=len(layout.type_k), create_atoms=atoms, mass=_num(model.mass), contact_comment=comment,
                 pair_style=pair_style, pair_modify=pair_modify, pair_coeffs="\n".join(coeffs),
                 skin=_num(0.1 * d), walls=_walls(m, model, layout),
                 source_id=m.source_index + 1, input1_id=m.input1 + 1, input2_id=m.input2 + 1)


def fire_component_tolerance(model: Model) -> float:
    """LAMMPS has no one-norm: a max-component tolerance of fire_ftol/60 bounds the published
    sum |F| < fire_ftol for the 30-disk lattice; it is kept per component for larger ones,
    whose one-norm would otherwise fall below round-off."""
    return model.fire_ftol / 60


def relax(m: Material, model: Model) -> str:
    d = m.lattice.diameter
    ftol = fire_component_tolerance(model)
    return _fill("relax.lmp", ftol=_num(ftol), fire_ftol=_num(model.fire_ftol),
                 fire_dt=_num(0.01 * d * math.sqrt(10 / 11)), maxiter=max(100_000, 400 * m.n))


def case_amplitudes(case: str, amplitude: float) -> tuple[float, float]:
    return (amplitude if case[0] == "1" else 0.0, amplitude if case[1] == "1" else 0.0)


def _damping_fixes(model: Model) -> str:
    b = model.damping
    prev = ["fix             vprev mobile store/state 1 vx vy",
            "variable        dampx atom {c}*f_vprev[1]",
            "variable        dampy atom {c}*f_vprev[2]",
            "fix             damping_prev mobile addforce v_dampx v_dampy 0.0"]
    if model.damping_scheme == "half-step":
        return f"fix             damping mobile viscous {_num(b)}"
    if model.damping_scheme == "published":
        # -B v^{n-1}: the velocity at the end of the previous step, stored by fix store/state.
        return "\n".join(prev).replace("{c}", _num(-b))
    # -B (2 v^{n-1/2} - v^{n-1}) = -B (v^{n-1/2} + dt/2 a^{n-1}): an O(dt^2) estimate of v^n.
    return "\n".join([f"fix             damping mobile viscous {_num(2 * b)}"] + prev).replace("{c}", _num(b))


def record_variables(tracked: list[int]) -> list[str]:
    return [f"x{int(i) + 1}" for i in tracked]


def case(m: Material, model: Model, case_name: str, omega: float, tracked: list[int],
         dump_file: str | None = None) -> str:
    a1, a2 = case_amplitudes(case_name, model.amplitude)
    period = 2 * math.pi / omega
    phase = m.phase if m.phase is not None else model.phase
    if phase == 0.0:
        drive2 = f"fix             drive_input2 input2 move wiggle {_num(a2)} 0.0 0.0 {_num(period)}"
    else:
        w, ph, a = _num(omega), _num(phase), _num(a2)
        dt = _num(model.timestep(m.lattice))
        drive2 = "\n".join([
            f"variable        in2x equal {a}*sin({w}*elapsed*{dt}+{ph})",
            f"variable        in2v equal {a}*{w}*cos({w}*elapsed*{dt}+{ph})",
            "fix             drive_input2 input2 move variable v_in2x NULL NULL v_in2v NULL NULL"])
    names = record_variables(tracked)
    record = [f"variable        {n} equal x[{int(i) + 1}]" for n, i in zip(names, tracked)]
    record.append("fix             record all vector 1 " + " ".join(f"v_{n}" for n in names))
    dumps = ""
    if dump_file is not None:
        track_ids = sorted({m.source_index, m.input1, m.input2, *tracked})
        dumps = _fill("dump.lmp", tracked_ids=_ids(track_ids), dump_file=dump_file)
    return _fill("case.lmp", case=case_name, amplitude=_num(model.amplitude), a1=_num(a1), a2=_num(a2),
                 omega=_num(omega), dt=_num(model.timestep(m.lattice)), period=_num(period),
                 drive_input2=drive2, damping=_num(model.damping), damping_scheme=model.damping_scheme,
                 damping_fixes=_damping_fixes(model), port_ids=_ids([m.source_index, m.input1, m.input2]),
                 record="\n".join(record), dumps=dumps, nrun=model.steps - 1)


def case_cleanup(model: Model, tracked: list[int], phase: bool) -> list[str]:
    """Commands that undo ``case`` so the next case starts from the same definitions."""
    cmds = ["unfix record", "unfix integrate", "unfix drive_source", "unfix drive_input1", "unfix drive_input2"]
    cmds += {"half-step": ["unfix damping"],
             "published": ["unfix damping_prev", "unfix vprev"],
             "second-order": ["unfix damping", "unfix damping_prev", "unfix vprev"]}[model.damping_scheme]
    return cmds


def case_file_name(case_name: str, omega: float) -> str:
    return f"case_{case_name}_w{omega:g}.lmp"


def dump_file_name(case_name: str, omega: float) -> str:
    return f"case_{case_name}_w{omega:g}.dump"


def files(m: Material, model: Model, omegas: list[float]) -> dict[str, str]:
    """Every input of a material: ``relax.lmp`` and one self-contained file per case and omega."""
    tracked = [m.output_index]
    sys_, rel = system(m, model), relax(m, model)
    out = {"relax.lmp": _header(m, model, "granwork: relaxation of the material (writes relaxed.dump)")
           + sys_ + "\n" + rel + "\n" + _fill("write_relaxed.lmp")}
    for w in omegas:
        for c in CASES:
            out[case_file_name(c, w)] = (
                _header(m, model, f"granwork: input case {c} at omega {w:g} (relaxation, then the driven run)")
                + sys_ + "\n" + rel + "\n" + case(m, model, c, w, tracked, dump_file_name(c, w)))
    return out
