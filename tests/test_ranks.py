"""--ranks-per-evaluation K: one LAMMPS spread over K MPI ranks gives the serial gains to 1e-9;
batches spread over several groups come back in order; rank 0 alone reports and writes."""
import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

from granwork.bench.speed import random_materials
from granwork.evaluation import evaluate
from granwork.md.engine import LammpsEngine
from granwork.system.model import model_for

VENV_BIN = Path(sys.executable).parent
GRANWORK = [sys.executable, "-m", "granwork.cli"]


def _write(path: Path, mats) -> None:
    rows = []
    for m in mats:
        d = m.to_dict()
        d.update(rows=m.lattice.rows, cols=m.lattice.cols)
        rows.append(d)
    path.write_text(json.dumps({"materials": rows} if len(rows) > 1 else rows[0]))


def _mpi(n: int, args, cwd, timeout=120):
    p = subprocess.run([str(VENV_BIN / "mpiexec"), "-n", str(n), *GRANWORK, *args], cwd=cwd,
                       capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, p.stderr
    return p


def _serial_gains(mats, model):
    eng = LammpsEngine()
    try:
        return [evaluate(m, model, [10.0], eng) for m in mats]
    finally:
        eng.close()


def test_one_material_on_two_ranks_matches_serial(tmp_path):
    m = random_materials(1, np.random.default_rng(20), 20, 20)[0]
    _write(tmp_path / "m.json", [m])
    p = _mpi(2, ["evaluate", "m.json", "--ranks-per-evaluation", "2", "--json"], tmp_path)
    lines = p.stdout.splitlines()
    assert len(lines) == 1  # only world rank 0 prints
    rec = json.loads(lines[0])
    (ref,) = _serial_gains([m], model_for())
    assert rec["status"] == "ok" and ref.ok
    np.testing.assert_allclose([rec["gains"][c] for c in ("00", "01", "10", "11")], ref.gains[10.0],
                               rtol=1e-9, atol=0)


def test_batch_over_two_groups_keeps_the_order(tmp_path):
    mats = random_materials(3, np.random.default_rng(7))
    _write(tmp_path / "b.json", mats)
    p = _mpi(4, ["evaluate", "--batch", "b.json", "--ranks-per-evaluation", "2", "--json"], tmp_path)
    recs = [json.loads(ln) for ln in p.stdout.splitlines()]
    refs = _serial_gains(mats, model_for())
    assert len(recs) == 3
    for rec, ref in zip(recs, refs):
        np.testing.assert_allclose([rec["gains"][c] for c in ("00", "01", "10", "11")], ref.gains[10.0],
                                   rtol=1e-9, atol=0)


def test_ranks_must_divide_the_world(tmp_path):
    m = random_materials(1, np.random.default_rng(1))[0]
    _write(tmp_path / "m.json", [m])
    p = subprocess.run([*GRANWORK, "evaluate", "m.json", "--ranks-per-evaluation", "2"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--ranks-per-evaluation" in p.stderr and p.stdout == ""


def test_evolve_on_groups_of_two_matches_serial(tmp_path):
    args = ["evolve", "--engine", "lammps", "--population", "4", "--generations", "1", "--seed", "2", "--quiet"]
    subprocess.run([*GRANWORK, *args, "--out", "serial"], cwd=tmp_path, check=True, capture_output=True, timeout=120)
    _mpi(2, [*args, "--out", "groups", "--ranks-per-evaluation", "2"], tmp_path)
    with h5py.File(tmp_path / "serial" / "run.h5") as a, h5py.File(tmp_path / "groups" / "run.h5") as b:
        execution = json.loads(b["parameters"].attrs["execution"])
        assert execution["runner"] == "mpi-groups" and execution["ranks_per_evaluation"] == 2
        names = []
        a.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) and not n.startswith("timing") else None)
        assert names
        for n in names:
            x, y = a[n][...], b[n][...]
            if x.dtype.kind == "f":
                # the error estimate is a difference of nearly equal gains: 1e-9 of the gains is
                # ~1e-9 of the estimate's own size only to 1e-6 (measured 2e-9 relative)
                rtol = 1e-6 if n.endswith("error_estimate") else 1e-9
                np.testing.assert_allclose(y, x, rtol=rtol, atol=1e-12, err_msg=n)
            else:
                assert np.array_equal(x, y), n


def test_bench_ranks_table(tmp_path):
    """granwork bench ranks: both relaxation settings, the packings and gains of 2 ranks against 1,
    rank 0 alone printing."""
    p = _mpi(2, ["bench", "ranks", "--side", "8", "--fidelity", "published", "--json"], tmp_path)
    rows = [json.loads(line) for line in p.stdout.splitlines()]
    assert [r["relax_newton"] for r in rows] == [False, True]
    for r in rows:
        assert r["ranks"] == 2 and r["atoms_per_copy"] == 64
        assert r["gain_error"] < 1e-9 and r["position_difference"] < 1e-9
