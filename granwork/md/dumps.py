"""Read the trajectories that rendered inputs write (LAMMPS text dumps, ``id xu y`` columns)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from granwork.errors import InputError


def read_dump(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A ``dump custom ... id xu y`` file -> (steps ``[t]``, ids ``[n]``, positions ``[t, n, 2]``)."""
    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except OSError as err:
        raise InputError(str(p), f"cannot be read ({err.strerror or err})") from None
    steps, frames, ids = [], [], None
    i = 0
    try:
        while i < len(lines):
            if lines[i].startswith("ITEM: TIMESTEP"):
                steps.append(int(lines[i + 1]))
                natoms = int(lines[i + 3])
                cols = lines[i + 8].split()[2:]
                rows = np.array([lines[i + 9 + j].split() for j in range(natoms)], dtype=float)
                table = dict(zip(cols, rows.T))
                frame_ids = table["id"].astype(int)
                if ids is None:
                    ids = frame_ids
                elif not np.array_equal(ids, frame_ids):
                    raise ValueError("the atoms change between snapshots")
                frames.append(np.column_stack([table["xu"], table["y"]]))
                i += 9 + natoms
            else:
                i += 1
    except (IndexError, KeyError, ValueError) as err:
        raise InputError(str(p), f"is not a granwork trajectory dump ({err})") from None
    if not frames:
        raise InputError(str(p), "holds no snapshots")
    return np.array(steps), ids, np.array(frames)
