"""The LAMMPS side: one in-process LAMMPS instance per process that relaxes a material and runs
its driven cases from the rendered input text, handing back the recorded trajectories.

Nothing here steps the simulation from Python: the relaxation is one ``minimize`` and all driven
cases of a material (every input case at every omega) are one ``run`` of stacked copies (see
``render``), whose per-step positions ``fix vector`` keeps; they are read once at the end.

The engine contract, shared with ``granwork.linear.engine.LinearEngine``: ``relax(m, model)``
gives a ``Packing``; ``drive(m, model, packing, scene, tracked)`` gives a ``Run`` with one
``Trace`` per scene item; ``granwork.measure.gains.gains`` turns a run into gains.
"""
from __future__ import annotations

import ctypes
import functools
import time

import numpy as np

from granwork.errors import SimulationFailed
from granwork.linear import orbit
from granwork.linear.discrete import initial_states
from granwork.md import render
from granwork.system.state import Packing, Run, Trace
from granwork.system.drive import CASES, Scene
from granwork.system.geometry import Lattice
from granwork.system.material import Material
from granwork.system.model import Model, fire_component_tolerance, relaxation_tolerance
from granwork.system.contact import law as contact_law


def _lammps_message(err: Exception) -> str:
    text = str(err).strip().splitlines()
    msg = text[0] if text else type(err).__name__
    msg = msg.replace("ERROR: ", "LAMMPS: ", 1)
    if "Lost atoms" in msg:  # what it means here: disks left the box through the walls
        msg += " (disks pushed through the walls: the drive is too strong for this packing; lower --amplitude)"
    return msg


def near_site(x: np.ndarray, site: np.ndarray, period: float) -> np.ndarray:
    """x shifted by whole periods to lie within half a period of ``site`` (broadcasting)."""
    return site + (x - site + period / 2) % period - period / 2


class LammpsEngine:
    """Reusable LAMMPS instance (``-screen none -log none``) on ``MPI.COMM_SELF``, or on ``comm``:
    a group of ranks that all make the same calls (``--ranks-per-evaluation``), LAMMPS splitting
    the box among them. Every rank of the group gets the same results (atoms gathered by id)."""

    name = "lammps"

    def __init__(self, comm=None):
        self._lmp = None
        self._comm = comm  # None: MPI.COMM_SELF
        # LAMMPS caches a vector variable's value by timestep, even across a delete and a
        # redefinition, so each read must happen on a step no earlier read used: the clock keeps
        # timesteps increasing over the life of the instance.
        self._clock = 0

    @property
    def lmp(self):
        if self._lmp is None:
            from mpi4py import MPI  # loads libmpi for the lammps wheel (STACK.md)
            import lammps
            comm = MPI.COMM_SELF if self._comm is None else self._comm
            self._lmp = lammps.lammps(cmdargs=["-screen", "none", "-log", "none", "-nocite"], comm=comm)
        return self._lmp

    def version(self) -> int:
        return self.lmp.version()

    def close(self) -> None:
        if self._lmp is not None:
            self._lmp.close()
            self._lmp = None

    def _commands(self, text: str) -> None:
        try:
            self.lmp.commands_string(text)
        except Exception as err:  # LAMMPS errors arrive as plain Exception
            self.close()  # a half-run instance is not trusted again
            raise SimulationFailed(_lammps_message(err)) from None

    @property
    def ranks(self) -> int:
        return 1 if self._comm is None else self._comm.Get_size()

    def _atoms(self, name: str, n: int, width: int | None = 2) -> np.ndarray:
        """Per-atom ``name`` of all n atoms ``[n, width]``, in id order."""
        if self.ranks > 1:
            return self._gathered(name, n, width)
        lmp = self.lmp
        nlocal = lmp.extract_setting("nlocal")
        if nlocal != n:
            raise SimulationFailed(f"lost atoms: {n - nlocal} of {n}")
        ids = np.array(lmp.numpy.extract_atom("id")[:n])
        data = np.array(lmp.numpy.extract_atom(name)[:n])
        data = data[np.argsort(ids)]
        return data[:, :width] if width else data

    def _gathered(self, name: str, n: int, width: int | None) -> np.ndarray:
        # extract_atom holds a rank's own atoms only; gather_atoms collects all of them by id
        # (atom_modify map array) onto every rank of the group, so every rank checks alike
        lmp = self.lmp
        natoms = int(lmp.extract_global("natoms"))
        if natoms != n:
            raise SimulationFailed(f"lost atoms: {n - natoms} of {n}")
        data = np.ctypeslib.as_array(lmp.gather_atoms(name, 1, 3)).reshape(n, 3).copy()
        return data[:, :width] if width else data

    def _vector(self, name: str) -> np.ndarray:
        """A vector-style variable as an array, copied in one go (the wrapper copies per element)."""
        lmp = self.lmp
        lib = lmp.lib
        lib.lammps_extract_variable.restype = ctypes.POINTER(ctypes.c_int)
        size_ptr = lib.lammps_extract_variable(lmp.lmp, name.encode(), b"LMP_SIZE_VECTOR")
        if not size_ptr:
            raise SimulationFailed(f"LAMMPS returned no data for {name}")
        size = size_ptr[0]
        lib.lammps_free(size_ptr)
        lib.lammps_extract_variable.restype = ctypes.POINTER(ctypes.c_double)
        data = lib.lammps_extract_variable(lmp.lmp, name.encode(), None)
        if not data:
            raise SimulationFailed(f"LAMMPS returned no data for {name}")
        return np.ctypeslib.as_array(data, shape=(size,)).copy()  # internal memory: copy, never free

    def relax(self, m: Material, model: Model) -> Packing:
        """FIRE from the lattice (``min_style fire``), checked against the relaxation criterion."""
        t0 = time.perf_counter()
        scene: Scene = ((CASES[0], float(model.omega)),)  # one copy; relaxation ignores the drive
        self._commands("clear\n" + render.system(m, model, scene) + "\n" + render.relax(m, model))
        n = m.n
        x = self._atoms("x", n)
        f = self._atoms("f", n)
        if not np.all(np.isfinite(x)):
            raise SimulationFailed("relaxation gave non-finite positions")
        tol = fire_component_tolerance(model, n)
        if not np.max(np.abs(f)) < tol * (1 + 1e-9):
            raise SimulationFailed(f"relaxation did not converge (max |F| component {np.max(np.abs(f)):.3g} > {tol:.3g})")
        self._check_walls(m, x, 0.0)
        lat = m.lattice
        native = x.copy()  # exactly LAMMPS's numbers, wrapped into the box: the driven runs start here
        x[:, 0] = near_site(x[:, 0], lat.positions()[:, 0], lat.lx)
        if model.relax_newton:
            x, native = _refined(m, model, x, native)
        return Packing(relaxed=x, native=native, iterations=int(self.lmp.extract_global("ntimestep")),
                       seconds=time.perf_counter() - t0)

    def _check_walls(self, m: Material, pos: np.ndarray, offset: float) -> None:
        # Walls act on the wall rows only (render._walls). An interior disk within D/2 of a wall
        # would feel nothing there, so such a packing is refused rather than scored wrongly.
        # A wall-row disk meets only its own row's wall: z-stacked copies give the bottom and the
        # top row's classes one fix, each its own face (render._face_walls), so a wall-row disk
        # within D/2 of the other wall is refused too.
        lat = m.lattice
        r = lat.diameter / 2
        if lat.rows >= 2:
            bottom, top = _wall_row(lat.rows, lat.cols, 0), _wall_row(lat.rows, lat.cols, lat.rows - 1)
            if np.max(pos[bottom, 1] - offset) > lat.ly - r or np.min(pos[top, 1] - offset) < r:
                raise SimulationFailed("a wall-row disk reached the other wall (the packing rearranged)")
        interior = _interior(lat.rows, lat.cols)
        if interior.size == 0:
            return
        y = pos[interior, 1] - offset  # the copy's y offset (render.copy_shift)
        if np.min(y) < r or np.max(y) > lat.ly - r:
            raise SimulationFailed("an interior disk reached a wall (the packing rearranged)")

    def drive(self, m: Material, model: Model, packing: Packing, scene: Scene, tracked: list[int]) -> Run:
        """Every item of ``scene`` from ``packing``, as few LAMMPS runs as the group limit allows."""
        t0 = time.perf_counter()
        traces: list[Trace] = []
        starts: list[str] = []
        for part in _split(m, model, scene):
            part_traces, part_starts = self._drive_part(m, model, packing, part, list(tracked))
            traces += part_traces
            starts += part_starts
        meta = {"orbit_start": starts} if model.orbit_warm_start else {}
        return Run(packing, tuple(scene), list(tracked), traces, model, time.perf_counter() - t0, meta=meta)

    def _drive_part(self, m: Material, model: Model, packing: Packing, scene: Scene,
                    tracked: list[int]) -> tuple[list[Trace], list[str]]:
        start = ""
        starts: list[str] = []
        if model.warm_start:
            if model.orbit_start != "off":
                states, starts = orbit.initial_states(m, model, packing.native, scene, model.orbit_start,
                                                      orbit_positions=packing.relaxed)
            else:
                states = initial_states(m, model, packing.native, scene)
            start = render.warm_start(m, model, packing.native, scene, states) + "\n"
        self._commands("clear\n" + render.system(m, model, scene, packing.native, minimize=False) + "\n" + start
                       + f"reset_timestep {self._clock}\n" + render.case(m, model, scene, tracked))
        cols = render.record_columns(m, scene, tracked)
        try:
            data = []
            for j in range(1, len(cols) + 1):
                src = "f_record" if len(cols) == 1 else f"f_record[{j}]"
                self.lmp.command(f"variable rec{j} vector {src}")
                data.append(self._vector(f"rec{j}"))
            self._clock = int(self.lmp.extract_global("ntimestep")) + 1
            final = self._atoms("x", m.n * len(scene))
        except SimulationFailed:
            raise
        except Exception as err:
            self.close()
            raise SimulationFailed(_lammps_message(err)) from None
        xs = np.vstack(data)
        if xs.shape[1] != model.steps:
            raise SimulationFailed(f"recorded {xs.shape[1]} samples, expected {model.steps}")
        if not np.all(np.isfinite(xs)):
            raise SimulationFailed("non-finite positions in the driven run")
        lat = m.lattice
        site = packing.relaxed[[i for _, i in cols], 0][:, None]
        xs = near_site(xs, site, lat.lx)  # undo the periodic wrap (steps are far below Lx/2)
        if np.max(np.abs(xs - site)) > lat.diameter:
            raise SimulationFailed("a tracked disk moved more than a diameter (unstable run)")
        _check_growth(xs[:, model.record_start():])
        dy = render.copy_shift(m, model, scene)[0]
        for c in range(len(scene)):
            self._check_walls(m, final[c * m.n:(c + 1) * m.n], c * dy)
        k = len(tracked)
        return [Trace(x=xs[c * k:(c + 1) * k], discrete=True) for c in range(len(scene))], starts


@functools.lru_cache(maxsize=16)
def _interior(rows: int, cols: int) -> np.ndarray:
    """Particle indices off the wall rows of a rows x cols lattice (read-only; checked five times
    an evaluation)."""
    lat = Lattice(rows, cols)
    out = np.setdiff1d(np.arange(lat.n), lat.wall_rows())
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=16)
def _wall_row(rows: int, cols: int, row: int) -> np.ndarray:
    """Particle indices of one row of a rows x cols lattice (read-only)."""
    out = np.arange(row * cols, (row + 1) * cols)
    out.flags.writeable = False
    return out


def _refined(m: Material, model: Model, x: np.ndarray, native: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """FIRE's packing (near the sites, and as LAMMPS wrapped it) moved to the exact energy minimum.

    FIRE stops anywhere inside its tolerance, and where depends on the order of the force sums,
    so on another number of ranks it stops elsewhere: on 100 x 100 the gains then differ by 5e-6.
    Newton from there (two steps at least: to the tolerance, then one past it onto round-off) gives
    one minimum, the one the linear engine relaxes to from the lattice."""
    from granwork.linear import packing as linear
    lat = m.lattice
    try:
        q = linear.relax(x, m.k, lat.diameter, lat.lx, lat.ly, model.mixing, contact_law(model), method="newton",
                         tol=relaxation_tolerance(model, m.n))
    except linear.RelaxationFailed as err:
        raise SimulationFailed(f"Newton refinement of the relaxation failed: {err}") from None
    # LAMMPS's own wrap of each disk kept: only the small move is added, and kept inside the box
    moved = native + (q - x)
    moved[:, 0] = np.mod(moved[:, 0], lat.lx)
    return q, moved


def _check_growth(x: np.ndarray) -> None:
    """A driven, damped packing settles to a periodic response; a swing that keeps growing over
    the recorded window is an unstable integration (energy growth), not a result."""
    n = x.shape[1]
    if n < 8:
        return
    early = np.ptp(x[:, : n // 2], axis=1)
    late = np.ptp(x[:, n // 2:], axis=1)
    if np.any((late > 2.0 * early) & (late > 1e-9)):
        raise SimulationFailed("energy growth: the response keeps growing over the recorded window")


def _split(m: Material, model: Model, scene: Scene) -> list[Scene]:
    parts, current = [], []
    for item in scene:
        trial = tuple(current + [item])
        if current and render.group_count(m, model, trial) > render.MAX_GROUPS:
            parts.append(tuple(current))
            current = [item]
        else:
            current.append(item)
    parts.append(tuple(current))
    return parts


_ENGINE: LammpsEngine | None = None


def shared_engine() -> LammpsEngine:
    """The process's one LAMMPS engine (created on first use)."""
    global _ENGINE
    if _ENGINE is None:
        _ENGINE = LammpsEngine()
    return _ENGINE
