"""--engine auto screens with the linear engine only where the linear model holds: a candidate
whose predicted contact opening makes the linear gains doubtful is scored by MD at once."""
from __future__ import annotations

import h5py
import numpy as np
import pytest

from granwork import cli

pytestmark = pytest.mark.lammps


def _generation0(run):
    with h5py.File(run / "run.h5", "r") as f:
        n = int(f["generations/count"][0])
        engines = [e.decode() if isinstance(e, bytes) else str(e) for e in f["individuals/engine"][:n]]
        return np.array(engines), f["individuals/error_estimate"][:n]


@pytest.mark.parametrize("amplitude, screened", [(1e-4, True), (4e-3, False)])
def test_auto_sends_doubtful_candidates_to_md(tmp_path, amplitude, screened):
    run = tmp_path / "run"
    assert cli.main(["evolve", "--engine", "auto", "--population", "6", "--generations", "1", "--quiet",
                     "--amplitude", str(amplitude), "--out", str(run)]) == 0
    engines, estimate = _generation0(run)
    assert np.all(np.isfinite(estimate))
    if screened:  # far below opening: the linear screen stands (MD confirms the best only)
        assert (engines == "linear").sum() >= 4
    else:  # contacts open at this drive in these packings: every one scored by MD
        assert np.all(engines == "lammps")
