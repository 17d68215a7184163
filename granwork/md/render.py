"""Material + model -> LAMMPS input text, from the files in ``lammps_templates/``.

A *scene* is the list of (case, omega) runs simulated together: each gets its own copy of the
packing, stacked in y with a gap wider than a contact, so one LAMMPS ``run`` advances all four
input cases (and every frequency) at once and their per-step costs are paid once. A rendered
single-case input is the same text with a one-copy scene.

Rendering fills numbers and fixed identifiers only: every substituted value is produced here
from validated numbers (``_num`` / ``int``), so no field of a material file can place a LAMMPS
command in an input. Templates use ``@{name}`` placeholders because LAMMPS itself owns ``$``.
"""
from __future__ import annotations

import math
import string
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from granwork import __version__, resources
from granwork.system.material import Material
from granwork.system.model import Model
from granwork.system.drive import CASES, Scene, extras
from granwork.system.contact import law as contact_law, pair_stiffness, wca_eps_per_k
from granwork.system.model import effective_mass, fire_component_tolerance

MAX_GROUPS = 32  # LAMMPS's limit, "all" included
LJ_MIN = 2 ** (1 / 6)



class _Template(string.Template):
    delimiter = "@"


@lru_cache(maxsize=None)
def _template(name: str) -> _Template:
    return _Template(resources.templates().joinpath(name).read_text())


def _fill(name: str, **values) -> str:
    return _template(name).substitute(**values)


def _num(v: float) -> str:
    """A float as LAMMPS reads it back bit for bit."""
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"non-finite number {v!r} reached the renderer")
    return repr(v)


def _ids(atom_ids) -> str:
    return " ".join(str(int(i)) for i in atom_ids)


def pitch(m: Material) -> float:
    """y offset between copies: the slab plus two diameters of empty space."""
    return m.lattice.ly + 2 * m.lattice.diameter


def stacked_in_z(m: Material, model: Model, scene: Scene) -> bool:
    """Whether the copies of ``scene`` are stacked along z (a 3-d box) rather than along y.

    With the class walls (``grouped_walls``) and more than one copy, each class's fix wall/region
    over the union of the copies' slabs cost a third of the driven run (the union tests every
    slab for every wall disk at every step). Stacked along z, every copy lies between the same
    planes y = 0 and y = Ly, which are then the box's own faces: one ``fix wall/harmonic`` (or
    ``wall/lj126``) per class, with no region. The z coordinate never moves (no force, no
    velocity along it), and copies a pitch apart in z never touch. A single copy (the rendered
    files, the relaxation) and the per-atom walls stay in 2-d, stacked along y."""
    return len(scene) > 1 and grouped_walls(m, model, scene)


def copy_shift(m: Material, model: Model, scene: Scene) -> tuple[float, float]:
    """(y, z) offset between consecutive copies of ``scene`` (``stacked_in_z``)."""
    return (0.0, pitch(m)) if stacked_in_z(m, model, scene) else (pitch(m), 0.0)


def atom_id(m: Material, copy: int, particle: int) -> int:
    return copy * m.n + particle + 1


@dataclass(frozen=True)
class Layout:
    """Atom types and wall classes of a material: type t holds stiffness ``type_k[t-1]``."""
    type_k: tuple[float, ...]
    atom_type: tuple[int, ...]
    wall_classes: tuple[tuple[float, tuple[int, ...]], ...]  # (k, particle indices) per wall fix

    @classmethod
    @lru_cache(maxsize=256)
    def of(cls, m: Material) -> "Layout":
        type_k = tuple(sorted(set(m.stiffness)))
        index = {k: i + 1 for i, k in enumerate(type_k)}
        wall = m.lattice.wall_rows()
        classes = tuple((k, tuple(int(i) for i in wall if m.stiffness[i] == k))
                        for k in sorted(set(m.stiffness[i] for i in wall)))
        return cls(type_k, tuple(index[k] for k in m.stiffness), classes)


def _drive_groups(m: Material, model: Model, scene: Scene) -> tuple[list[tuple[str, list[int]]], list[int]]:
    """[(group name, atom ids)] of moving ports per omega (and phase-shifted input 2), and held ids.

    Copies with several frequencies move in groups ``sum<k>``/``sumphase<k>``; a port with its own
    noise moves alone in group ``noise_<atom id>``.
    """
    phase = m.phase if m.phase is not None else model.phase
    groups: dict[str, list[int]] = {}
    held: list[int] = []
    omegas = sorted({w for _, w in scene})
    combos = sorted({(item[1],) + extras(item)[0] for item in scene if extras(item)[0]})
    for r, item in enumerate(scene):
        c, w = item
        extra, noise = extras(item)
        if extra:
            k = combos.index((w,) + extra) + 1
            main, shifted = f"sum{k}", f"sumphase{k}"
        else:
            j = omegas.index(w) + 1
            main, shifted = f"drive_w{j}", f"phase_w{j}"
        src = atom_id(m, r, m.source_index)
        if m.source_index in noise:
            groups[f"noise_{src}"] = [src]
        else:
            groups.setdefault(main, []).append(src)
        for bit, port in zip(c, (m.input1, m.input2)):
            aid = atom_id(m, r, port)
            if bit == "0":
                held.append(aid)
            elif port in noise:
                groups[f"noise_{aid}"] = [aid]
            elif port == m.input2 and phase != 0.0:
                groups.setdefault(shifted, []).append(aid)
            else:
                groups.setdefault(main, []).append(aid)
    return list(groups.items()), held


def _group_signals(m: Material, model: Model, scene: Scene) -> dict[str, tuple[tuple[tuple[float, float], ...], np.ndarray | None]]:
    """For the groups of copies with extras: name -> (((omega, phase), ...) sine terms, noise or None)."""
    phase = m.phase if m.phase is not None else model.phase
    out = {}
    combos = sorted({(item[1],) + extras(item)[0] for item in scene if extras(item)[0]})
    for r, item in enumerate(scene):
        c, w = item
        extra, noise = extras(item)
        ws = (w,) + extra
        if extra:
            k = combos.index(ws) + 1
            out[f"sum{k}"] = (tuple((v, 0.0) for v in ws), None)
            out[f"sumphase{k}"] = (tuple((v, phase) for v in ws), None)
        for port, bit in ((m.source_index, "1"), (m.input1, c[0]), (m.input2, c[1])):
            if port in noise and bit == "1":
                ph = phase if port == m.input2 and port != m.source_index else 0.0
                out[f"noise_{atom_id(m, r, port)}"] = (tuple((v, ph) for v in ws), noise[port])
    return out


def _signal_lines(name: str, terms, noise: np.ndarray | None, model: Model, dt: float) -> list[str]:
    """fix move variable for a group whose x is a sum of sines (t from this run's start) plus noise."""
    a = _num(model.amplitude)
    wts = [f"{_num(w)}*elapsed*{_num(dt)}+{_num(ph)}" for w, ph in terms]
    x = "+".join(f"{a}*sin({wt})" for wt in wts)
    v = "+".join(f"{a}*{_num(w)}*cos({wt})" for (w, _), wt in zip(terms, wts))
    lines = []
    if noise is not None:
        if noise.shape != (model.steps,):
            raise ValueError(f"noise of {name} has shape {noise.shape}, expected ({model.steps},)")
        # step n of the run reads element n+1 (LAMMPS vectors count from 1)
        lines += [f"variable        {name}_n vector [" + ",".join(_num(z) for z in noise) + "]",
                  "variable        granwork_n1 equal elapsed+1"]
        x += f"+v_{name}_n[v_granwork_n1]"
    # y displacement and velocity are given as 0 so y is held (a NULL y would be integrated freely)
    lines += [f"variable        {name}_x equal {x}",
              f"variable        {name}_v equal {v}",
              "variable        granwork_zero equal 0.0",
              f"fix             {name} {name} move variable v_{name}_x v_granwork_zero NULL "
              f"v_{name}_v v_granwork_zero NULL"]
    return lines


def _other_groups(m: Material, model: Model, scene: Scene) -> int:
    # asked several times a render and a run (group_count, grouped_walls, stacked_in_z, copy_shift)
    try:
        return _other_groups_kept(m, model, scene)
    except TypeError:  # a scene item carrying noise arrays is not hashable
        return _count_other_groups(m, model, scene)


def _count_other_groups(m: Material, model: Model, scene: Scene) -> int:
    drives, held = _drive_groups(m, model, scene)
    return 3 + len(drives) + bool(held)  # all, mobile, tracked (dumps), ports


_other_groups_kept = lru_cache(maxsize=64)(_count_other_groups)


# Per step, each fix wall/region loops over every atom (its group mask), and the per-atom wall is
# one addforce whose formula LAMMPS parses again every step. Measured (CPU time of the driven run,
# accurate fidelity, best of 5): 5 x 6 in 4 copies 78 ns per atom-step grouped against
# 114 per-atom, 10 x 10 in 4 copies 60 against 67, in 8 copies 87 against 67; per-atom 49 at
# 40 x 40. So one fix per class only while classes x atoms is small, else the per-atom wall.
# (Measured with the class fixes on a union of the copies' slabs; stacked in z they are cheaper,
# 5 x 6 in 4 copies about 30% of the driven run less, so the bound may now be set too low.)
GROUPED_WALL_WORK = 10_000  # wall classes x atoms of the scene


def grouped_walls(m: Material, model: Model, scene: Scene) -> bool:
    """One fix wall per stiffness class (if they fit the groups and are cheaper), else per-atom walls."""
    classes = len(Layout.of(m).wall_classes)
    return (_other_groups(m, model, scene) + classes <= MAX_GROUPS
            and classes * m.n * len(scene) <= GROUPED_WALL_WORK)


def group_count(m: Material, model: Model, scene: Scene) -> int:
    walls = len(Layout.of(m).wall_classes) if grouped_walls(m, model, scene) else 1
    return _other_groups(m, model, scene) + walls


def _wca_eps_law(k, law: str, diameter: float):
    """The WCA epsilon of contacts of stiffness ``k`` (a float or an array) under contact law
    ``law``: the numpy law's (linear.packing._wca_eps), so LAMMPS gets the linear engine's bits."""
    from granwork.linear import packing as linear
    return linear._wca_eps(k, law, diameter)


def _wca_eps(k: float, model: Model, diameter: float) -> float:
    return float(_wca_eps_law(k, contact_law(model), diameter))


def _walls(m: Material, model: Model, scene: Scene, layout: Layout, minimize: bool = True) -> tuple[str, str]:
    lat = m.lattice
    r = lat.diameter / 2
    if stacked_in_z(m, model, scene):
        return "", _face_walls(m, model, scene, layout)
    h = pitch(m)
    slabs = [f"region          slab{c + 1} block INF INF {_num(c * h)} {_num(c * h + lat.ly)} INF INF"
             for c in range(len(scene))]
    if not grouped_walls(m, model, scene):
        return "\n".join(slabs), _per_atom_walls(m, model, scene, layout, minimize)
    if len(scene) > 1:
        slabs.append(f"region          slabs union {len(scene)} " + " ".join(f"slab{c + 1}" for c in range(len(scene))))
    region = "slabs" if len(scene) > 1 else "slab1"
    lines = []
    for j, (k, members) in enumerate(layout.wall_classes, start=1):
        ids = [atom_id(m, c, i) for c in range(len(scene)) for i in members]
        lines.append(f"group           wall{j} id {_ids(ids)}")
        if model.contact == "harmonic":
            args = f"harmonic {_num(k / (2 * r * r))} 0.0 {_num(r)}"
        else:
            args = f"lj126 {_num(_wca_eps(k, model, lat.diameter))} {_num(r / LJ_MIN)} {_num(r)}"
        lines.append(f"fix             wall{j} wall{j} wall/region {region} {args}")
        lines.append(f"fix_modify      wall{j} energy yes")
    return "\n".join(slabs), "\n".join(lines)


def _face_walls(m: Material, model: Model, scene: Scene, layout: Layout) -> str:
    """Copies stacked along z (``stacked_in_z``): fix walls on the box's faces y = 0 and y = Ly
    with the law of the class fixes' wall/region (E = eps (R - d)^2, or the shifted LJ 12-6, cut
    at R = D/2), for the wall rows of every copy.

    A fix has one epsilon per face, and a bottom-row disk only ever meets the bottom wall (the top
    one is Ly - 2R beyond its reach; ``engine._check_walls`` refuses a packing where a wall-row
    disk crossed to the other side), so one fix serves a stiffness class of the bottom row on
    its ylo face and one of the top row on its yhi face: half the fixes (each loops over every
    atom at every step), each disk still in exactly one of them, the same forces bit for bit."""
    lat = m.lattice
    r = lat.diameter / 2
    if lat.rows < 2:  # one row touches both walls: a fix per class with both faces
        sides = [((k, members), (k, members)) for k, members in layout.wall_classes]
    else:
        row = lambda i: i // lat.cols
        bottom = [(k, tuple(i for i in mem if row(i) == 0)) for k, mem in layout.wall_classes]
        top = [(k, tuple(i for i in mem if row(i) == lat.rows - 1)) for k, mem in layout.wall_classes]
        bottom, top = [c for c in bottom if c[1]], [c for c in top if c[1]]
        sides = [(bottom[j] if j < len(bottom) else None, top[j] if j < len(top) else None)
                 for j in range(max(len(bottom), len(top)))]
    lines = []
    for j, (lo, hi) in enumerate(sides, start=1):
        members = sorted(set((lo[1] if lo else ()) + (hi[1] if hi else ())))
        ids = [atom_id(m, c, i) for c in range(len(scene)) for i in members]
        lines.append(f"group           wall{j} id {_ids(ids)}")
        faces = []
        for face, coord, cls in (("ylo", "0.0", lo), ("yhi", _num(lat.ly), hi)):
            if cls is None:
                continue
            k = cls[0]
            if model.contact == "harmonic":
                style, args = "harmonic", f"{_num(k / (2 * r * r))} 0.0 {_num(r)}"
            else:
                style, args = "lj126", f"{_num(_wca_eps(k, model, lat.diameter))} {_num(r / LJ_MIN)} {_num(r)}"
            faces.append(f"{face} {coord} {args}")
        lines.append(f"fix             wall{j} wall{j} wall/{style} {' '.join(faces)} units box")
        lines.append(f"fix_modify      wall{j} energy yes")
    return "\n".join(lines)


def _per_atom_walls(m: Material, model: Model, scene: Scene, layout: Layout, minimize: bool = True) -> str:
    """Walls as one fix addforce on the wall rows of every copy, its formula reading each disk's
    stiffness (set per atom type: a type is one stiffness) and its copy's slab (set per slab
    region) from per-atom properties: a fixed number of commands and one fix at any size.

    The energy is given only where a minimisation needs it (LAMMPS requires it there); the
    driven run never reads it, and evaluating it would double the wall's per-step cost.
    """
    lat = m.lattice
    h = pitch(m)
    R = _num(lat.diameter / 2)
    members = [int(i) for i in lat.wall_rows()]
    lines = ["fix             wallprop all property/atom d_stiff d_ylo d_yhi"]
    for t, k in enumerate(layout.type_k, start=1):
        lines.append(f"set             type {t} d_stiff {_num(k)}")
    for c in range(len(scene)):
        lines.append(f"set             region slab{c + 1} d_ylo {_num(c * h)} d_yhi {_num(c * h + lat.ly)}")
    lines.append(f"group           wallrows id {_ids(atom_id(m, c, i) for c in range(len(scene)) for i in members)}")
    # distances to the copy's bottom and top walls, written out in the formula (a referenced
    # atom-style variable would be parsed again too)
    b, t = "(y-d_ylo)", "(d_yhi-y)"
    if model.contact == "harmonic":
        # E = 1/2 k (1 - d/R)^2 for d < R, d the distance to the bottom (b) or top (t) wall
        fy = f"d_stiff/{R}*(({b}<{R})*(1-{b}/{R})-({t}<{R})*(1-{t}/{R}))"
        pe = f"0.5*d_stiff*(({b}<{R})*(1-{b}/{R})^2+({t}<{R})*(1-{t}/{R})^2)"
    else:
        # WCA with epsilon = k/72 (touching match; relaxed: k times contact.wca_eps_per_k),
        # sigma = R/2^(1/6): F = 24 eps/d (2 (s/d)^12 - (s/d)^6), shifted E
        sg = _num(lat.diameter / 2 / LJ_MIN)
        eps = ("(d_stiff/72)" if contact_law(model) == "lj"
               else f"(d_stiff*{_num(wca_eps_per_k(contact_law(model), lat.diameter))})")
        f = lambda d: f"{eps}*24/{d}*(2*({sg}/{d})^12-({sg}/{d})^6)"
        e = lambda d: f"{eps}*(4*(({sg}/{d})^12-({sg}/{d})^6)+1)"
        fy = f"({b}<{R})*{f(b)}-({t}<{R})*{f(t)}"
        pe = f"({b}<{R})*{e(b)}+({t}<{R})*{e(t)}"
    lines.append(f"variable        wallfy atom {fy}")
    if minimize:
        lines.append(f"variable        wallpe atom {pe}")
        lines.append("fix             walls wallrows addforce 0.0 v_wallfy 0.0 energy v_wallpe")
        lines.append("fix_modify      walls energy yes")
    else:
        lines.append("fix             walls wallrows addforce 0.0 v_wallfy 0.0")
    return "\n".join(lines)


@lru_cache(maxsize=8)  # a material's relaxation and its drive render the same table
def _pair_coeffs(type_k: tuple[float, ...], mixing: str, contact: str, law: str, d: float) -> str:
    """The ``pair_coeff`` lines of every type pair a <= b (types numbered from 1 in ``type_k``).
    Computed over all pairs at once: a 30-type material has 465, which one at a time cost more
    than the rest of the render (numpy's float64 arithmetic gives the scalar's bits)."""
    k = np.array(type_k, float)
    a, b = np.triu_indices(len(k))
    kij = pair_stiffness(k[a], k[b], mixing)
    if contact == "harmonic":
        eps, tail = kij / (2 * d * d), f" {_num(d)}"
    else:
        eps, tail = _wca_eps_law(kij, law, d), f" {_num(d / LJ_MIN)} {_num(d)}"
    if not np.all(np.isfinite(eps)):
        raise ValueError("non-finite pair coefficient reached the renderer")
    return "\n".join(f"pair_coeff      {i} {j} {e!r}{tail}"
                      for i, j, e in zip((a + 1).tolist(), (b + 1).tolist(), eps.tolist()))


def system(m: Material, model: Model, scene: Scene, positions: np.ndarray | None = None,
           minimize: bool = True) -> str:
    """The packing in ``len(scene)`` copies; at ``positions`` [n, 2] (relaxed) or on the lattice.

    minimize: False for a text that only runs dynamics (the walls then skip their energy)."""
    lat = m.lattice
    layout = Layout.of(m)
    if group_count(m, model, scene) > MAX_GROUPS:
        raise ValueError(f"scene needs {group_count(m, model, scene)} LAMMPS groups, more than {MAX_GROUPS}")
    d = lat.diameter
    pos = lat.positions() if positions is None else np.asarray(positions, dtype=float)
    h = pitch(m)
    in_z = stacked_in_z(m, model, scene)
    dy, dz = copy_shift(m, model, scene)
    if not np.all(np.isfinite(pos)):
        raise ValueError("non-finite position reached the renderer")
    xs = pos[:, 0].tolist()
    atoms = "\n".join(f"create_atoms    {t} single {x!r} {y!r} {_num(c * dz)} remap yes"
                       for c in range(len(scene))
                       for t, x, y in zip(layout.atom_type, xs, (pos[:, 1] + c * dy).tolist()))
    coeffs = _pair_coeffs(layout.type_k, model.mixing, model.contact, contact_law(model), d)
    if model.contact == "harmonic":
        pair_style, pair_modify = "harmonic/cut", ""
        comment = "E = k_ij/(2 D^2) (D - r)^2 for r < D, i.e. 1/2 k_ij (1 - r/D)^2"
        wall_comment = "1/2 k_i (1 - d/R)^2, epsilon = k_i/(2 R^2), R = D/2"
    else:
        pair_style, pair_modify = f"lj/cut {_num(d)}", "pair_modify     shift yes"
        if contact_law(model) == "lj":
            comment = ("WCA, epsilon = k_ij/72 and sigma = D/2^(1/6): cut at its minimum r = D, "
                       "where its curvature is the harmonic k_ij/D^2")
            wall_comment = "WCA with epsilon = k_i/72, sigma = R/2^(1/6), cut at R = D/2"
        else:
            c = _num(wca_eps_per_k(contact_law(model), d))
            comment = (f"WCA, epsilon = {c} k_ij and sigma = D/2^(1/6), cut at its minimum r = D: its curvature "
                       f"at the lattice spacing r = D0 is the harmonic k_ij/D^2 (lj_match relaxed)")
            wall_comment = f"WCA with epsilon = {c} k_i, sigma = R/2^(1/6), cut at R = D/2 (matched at d = D0/2)"
    slabs, walls = _walls(m, model, scene, layout, minimize)
    drives, held = _drive_groups(m, model, scene)
    ports = [f"group           {name} id {_ids(ids)}" for name, ids in drives]
    if held:
        ports.append(f"group           held id {_ids(held)}")
    ports.append("group           mobile subtract all " + " ".join([n for n, _ in drives] + (["held"] if held else [])))
    if in_z:  # z from -pitch/2 to (copies - 1/2) pitch, not periodic
        box = f"0.0 {_num(lat.ly)} {_num(-h / 2)} {_num((len(scene) - 0.5) * h)}"
    else:
        box = f"0.0 {_num((len(scene) - 1) * h + lat.ly)} -0.5 0.5"
    return _fill("system.lmp", rows=lat.rows, cols=lat.cols, n=m.n, diameter=_num(d), lx=_num(lat.lx),
                 ly=_num(lat.ly), nrep=len(scene), pitch=_num(h), axis="z" if in_z else "y",
                 dimension=3 if in_z else 2, zbound="f" if in_z else "p", box_yz=box,
                 ntypes=len(layout.type_k), create_atoms=atoms, mass=_num(effective_mass(model, m.lattice)), contact_comment=comment,
                 pair_style=pair_style, pair_modify=pair_modify, pair_coeffs=coeffs,
                 skin=_num(0.1 * d), wall_comment=wall_comment, slabs=slabs, walls=walls,
                 port_groups="\n".join(ports))


def relax(m: Material, model: Model) -> str:
    d = m.lattice.diameter
    return _fill("relax.lmp", ftol=_num(fire_component_tolerance(model, m.n)), fire_ftol=_num(model.fire_ftol),
                 fire_dt=_num(0.01 * d * math.sqrt(10 / 11)), maxiter=max(100_000, 400 * m.n))


def _damping_fixes(model: Model) -> str:
    b = model.damping
    if model.damping_scheme in ("half-step", "second-order"):
        return f"fix             damping mobile viscous {_num(b)}"
    # published: -B v^{n-1}, the velocity at the end of the previous step, kept by fix store/state.
    return "\n".join(["fix             vprev mobile store/state 1 vx vy",
                      f"variable        dampx atom {_num(-b)}*f_vprev[1]",
                      f"variable        dampy atom {_num(-b)}*f_vprev[2]",
                      "fix             damping_prev mobile addforce v_dampx v_dampy 0.0"])


def record_columns(m: Material, scene: Scene, tracked: list[int]) -> list[tuple[int, int]]:
    """(copy, particle) of each column of ``fix record``, copy-major."""
    return [(c, i) for c in range(len(scene)) for i in tracked]


def case(m: Material, model: Model, scene: Scene, tracked: list[int], dump_file: str | None = None) -> str:
    dt = model.timestep(m.lattice)
    phase = m.phase if m.phase is not None else model.phase
    omegas = sorted({w for _, w in scene})
    drives, _ = _drive_groups(m, model, scene)
    lines = []
    signals = _group_signals(m, model, scene)
    for name, _ in drives:
        if name in signals:  # several frequencies or noise (Drive items)
            lines += _signal_lines(name, *signals[name], model, dt)
            continue
        w = omegas[int(name.rsplit("w", 1)[1]) - 1]
        a = _num(model.amplitude)
        if name.startswith("drive"):
            lines.append(f"fix             {name} {name} move wiggle {a} 0.0 0.0 {_num(2 * math.pi / w)}")
        else:
            # input 2 carries a phase: x = x_relaxed + a*sin(omega*t + phase), t from this run's start
            wt = f"{_num(w)}*elapsed*{_num(dt)}+{_num(phase)}"
            lines += [f"variable        {name}_x equal {a}*sin({wt})",
                      f"variable        {name}_v equal {a}*{_num(w)}*cos({wt})",
                      # y is given (zero) explicitly: fix move integrates a NULL component freely
                      "variable        granwork_zero equal 0.0",
                      f"fix             {name} {name} move variable v_{name}_x v_granwork_zero NULL "
                      f"v_{name}_v v_granwork_zero NULL"]
    cols = record_columns(m, scene, tracked)
    record = [f"variable        x{atom_id(m, c, i)} equal x[{atom_id(m, c, i)}]" for c, i in cols]
    record.append("fix             record all vector 1 " + " ".join(f"v_x{atom_id(m, c, i)}" for c, i in cols))
    dumps = ""
    if dump_file is not None:
        ids = sorted({atom_id(m, c, i) for c in range(len(scene))
                      for i in (m.source_index, m.input1, m.input2, *tracked)})
        dumps = _fill("dump.lmp", tracked_ids=_ids(ids), dump_file=dump_file)
    cases_comment = "; ".join(f"copy {r}: case {c} at omega {w:g}" for r, (c, w) in enumerate(scene))
    return _fill("case.lmp", cases_comment=cases_comment, amplitude=_num(model.amplitude), dt=_num(dt),
                 drives="\n".join(lines), damping=_num(model.damping), damping_scheme=model.damping_scheme,
                 damping_fixes=_damping_fixes(model), record="\n".join(record), dumps=dumps,
                 nrun=model.steps - 1)


def case_file_name(case_name: str, omega: float) -> str:
    return f"case_{case_name}_w{omega:g}.lmp"


def dump_file_name(case_name: str, omega: float) -> str:
    return f"case_{case_name}_w{omega:g}.dump"


def _header(m: Material, model: Model, what: str) -> str:
    lines = [f"# {what}",
             f"# Rendered by granwork {__version__}; runs unchanged with: lmp -in <this file>",
             "# material: " + " ".join(f"{k}={v}" for k, v in m.to_dict().items() if k != "stiffness"),
             "# stiffness: " + " ".join(f"{k:g}" for k in m.stiffness),
             "# model: " + " ".join(f"{k}={v}" for k, v in model.to_dict().items()),
             "# The gains granwork reports: run every case_*.lmp of this folder with lmp, then",
             "#   granwork evaluate --from-dumps <this folder> [--json]"]
    if model.linear_correction:
        lines.append("# which adds the linear time-step correction G_linear - G_linear,discrete to the gains "
                     "the dumps show (--json prints md_gains and correction apart)")
    if model.adaptive or model.rerun_above is not None:
        above = "tolerance" if model.adaptive else "rerun_above"
        lines.append(f"# Where a frequency's own error estimate exceeds {above}, granwork reports, for the cases whose "
                     "own estimates do, the gains of a later run instead, whose settle, record and dt_ratio evaluate "
                     "--json prints as \"rerun\" (its \"cases\" those cases): render with those (and --rerun-above "
                     "none) to reproduce them")
    if model.orbit_warm_start:
        lines.append("# The driven run starts on the periodic orbit of the discrete equations (harmonic balance, "
                     f"orbit_start {model.orbit_start}; the linear steady state where not asked for or unconverged)"
                     " (the set atom lines), not at rest")
    elif model.warm_start:
        lines.append("# The driven run starts on the discrete linear steady state (the set atom lines), not at rest")
    elif model.relax_newton:
        lines.append("# The driven run starts on the exact energy minimum (the set atom lines after FIRE)")
    return "\n".join(lines + [""])


def refined(m: Material, model: Model, positions: np.ndarray, scene: Scene) -> str:
    """``set atom`` lines putting every disk of every copy at ``positions`` ``[n, 2]``."""
    h = copy_shift(m, model, scene)[0]
    lines = [f"set             atom {atom_id(m, c, i)} x {_num(positions[i, 0])} y {_num(positions[i, 1] + c * h)}"
             for c in range(len(scene)) for i in range(m.n)]
    return _fill("refined.lmp", set_lines="\n".join(lines))


def warm_start(m: Material, model: Model, positions: np.ndarray, scene: Scene, states: np.ndarray) -> str:
    """``set atom`` lines putting every free disk of every copy on its initial state.

    positions ``[n, 2]`` relaxed; states ``[len(scene), n, 4]`` (dx, dy, vx, vy) per copy, from
    ``granwork.linear.discrete.initial_states``; the ports are left to the drive.
    """
    ports = {m.source_index, m.input1, m.input2}
    h = copy_shift(m, model, scene)[0]  # y offset of copy c (0 where the copies are stacked in z)
    lines = []
    for c in range(len(scene)):
        for i in range(m.n):
            if i in ports:
                continue
            dx, dy, vx, vy = states[c, i]
            x, y = positions[i, 0] + dx, positions[i, 1] + c * h + dy
            lines.append(f"set             atom {atom_id(m, c, i)} x {_num(x)} y {_num(y)} "
                         f"vx {_num(vx)} vy {_num(vy)}")
    return _fill("warm_start.lmp", set_lines="\n".join(lines))


def files(m: Material, model: Model, omegas: list[float], warm=None) -> dict[str, str]:
    """Every input of a material: ``relax.lmp`` and one self-contained file per case and omega.

    warm: with a warm-starting model, ``(positions [n, 2], {(case, omega): states [1, n, 4]})``,
    the relaxed packing and each case's initial state (``granwork.linear.discrete``); with
    ``relax_newton`` alone, ``(positions, None)``: the exact minimum the driven run starts from.
    """
    tracked = [m.output_index]
    first: Scene = ((CASES[0], float(omegas[0])),)
    out = {"relax.lmp": _header(m, model, "granwork: relaxation of the material (writes relaxed.dump)")
           + system(m, model, first) + "\n" + relax(m, model) + "\n" + _fill("write_relaxed.lmp")}
    if (model.warm_start or model.relax_newton) and warm is None:
        raise ValueError("a warm-starting or Newton-refined model needs the relaxed packing (warm=...)")
    for w in omegas:
        for c in CASES:
            scene: Scene = ((c, float(w)),)
            if model.warm_start:
                start = warm_start(m, model, warm[0], scene, warm[1][(c, float(w))]) + "\n"
            else:
                start = refined(m, model, warm[0], scene) + "\n" if model.relax_newton else ""
            out[case_file_name(c, w)] = (
                _header(m, model, f"granwork: input case {c} at omega {w:g} (relaxation, then the driven run)")
                + system(m, model, scene) + "\n" + relax(m, model) + "\n" + start
                + case(m, model, scene, tracked, dump_file_name(c, w)))
    return out
