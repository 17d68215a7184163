"""Every figure command writes a real image from a small input; the packing drawing is complete."""
from __future__ import annotations

import csv
import json
import struct
from pathlib import Path

import numpy as np
import pytest

from granwork import cli
from granwork.figures import analysis as figures
from granwork.analysis import modes, particle_map, response, robustness, sweep
from granwork.md.engine import shared_engine
from granwork.evaluation import make_engine
from granwork.system.material import from_dict
from granwork.system.model import Model
from granwork.measure.score import CASES as SCORE_CASES

from conftest import DATA

REF = DATA / "single_nand_seed1.json"
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def best_file(tmp_path_factory):
    m = json.loads(REF.read_text())["materials"][0]
    p = tmp_path_factory.mktemp("mat") / "best.json"
    p.write_text(json.dumps({k: m[k] for k in ("stiffness", "input1", "input2")}))
    return p


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG, f"{path} is not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def _check_png(path: Path, min_w=800, min_h=500, min_bytes=30_000):
    w, h = png_size(path)
    assert w >= min_w and h >= min_h, (w, h)
    assert path.stat().st_size >= min_bytes
    # not blank: a real drawing has many distinct colours
    import matplotlib.image as mpimg
    img = mpimg.imread(path)
    assert len(np.unique(img.reshape(-1, img.shape[-1])[::7], axis=0)) > 50


def _csv(path: Path) -> tuple[list[str], list[list[str]]]:
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def _floats(rows, cols) -> np.ndarray:
    return np.array([[float(r[c]) for c in cols] for r in rows])


def _model_of(out: Path, name: str) -> Model:
    """The model a command wrote into its JSON; the in-process analysis is rerun with it."""
    return Model(**json.loads((out / name).read_text())["model"])


GAINS = [f"G{c}" for c in SCORE_CASES]


def _check_response(out, m):
    rec = json.loads((out / "response.json").read_text())
    res = response.response(m, _model_of(out, "response.json"), 10.0, shared_engine())
    head, rows = _csv(out / "response_signals.csv")
    assert head == ["t", "case", *response.PORT_NAMES]
    assert len(rows) == 4 * len(res.t) and rec["steps"] == len(res.t)
    signals = {}
    for j, c in enumerate(SCORE_CASES):
        part = rows[j * len(res.t):(j + 1) * len(res.t)]
        assert {r[1] for r in part} == {c}
        sig = signals[c] = _floats(part, range(2, 6)).T  # [4, steps]
        np.testing.assert_array_equal(_floats(part, [0])[:, 0], res.t)
        np.testing.assert_array_equal(sig, res.signals[c])
        # independent of the analysis: the ports carry the prescribed drive A sin(omega t)
        drive = 1e-3 * np.sin(10.0 * res.t)
        np.testing.assert_allclose(sig[0], drive, rtol=0, atol=1e-12)
        for port, bit in ((1, c[0]), (2, c[1])):
            np.testing.assert_allclose(sig[port], drive * (bit == "1"), rtol=0, atol=1e-12)
    head, rows = _csv(out / "response_spectra.csv")
    assert head == ["omega", "case", *response.PORT_NAMES]
    for j, c in enumerate(SCORE_CASES):
        part = rows[j * len(res.freq):(j + 1) * len(res.freq)]
        assert {r[1] for r in part} == {c}
        np.testing.assert_array_equal(_floats(part, [0])[:, 0], res.freq)
        # the spectrum of the recorded window of the signals file
        sig = signals[c][:, rec["record_start"]:]
        np.testing.assert_allclose(_floats(part, range(2, 6)).T, np.abs(np.fft.rfft(sig))[:, 1:] / sig.shape[1],
                                   rtol=1e-12, atol=1e-18)
    assert [rec["gains"][c] for c in SCORE_CASES] == res.gains.tolist()
    assert rec["fitness"] == res.fitness and rec["dt"] == res.dt


def _check_sweep(out, m):
    sw = sweep.sweep(m, _model_of(out, "sweep.json"), np.arange(2.0, 31.0, 2.0), make_engine("linear"))
    head, rows = _csv(out / "sweep.csv")
    assert head == ["omega", *GAINS, "fitness", "nandness", "nandness_peak"]
    np.testing.assert_array_equal(_floats(rows, [0])[:, 0], np.arange(2.0, 31.0, 2.0))
    np.testing.assert_array_equal(_floats(rows, range(1, 5)), sw.gains)
    np.testing.assert_array_equal(_floats(rows, [5])[:, 0], sw.fitness)
    np.testing.assert_array_equal(_floats(rows, [6])[:, 0], sw.nandness)
    peaks = [float(r[0]) for r in rows if r[7] == "1"]
    assert peaks == json.loads((out / "sweep.json").read_text())["nandness_peaks"] and peaks


def _check_map(out, m):
    pm = particle_map.particle_map(m, _model_of(out, "map.json"), [10.0, 20.0], make_engine("linear"))
    head, rows = _csv(out / "map.csv")
    assert head == ["omega", "particle", *GAINS, "fitness", "nandness"]
    parts = [i for i in range(30) if i not in (3, 29, 2)]
    assert [(float(r[0]), int(r[1])) for r in rows] == [(w, i) for w in (10.0, 20.0) for i in parts]
    for j, w in enumerate((10.0, 20.0)):
        block = rows[j * len(parts):(j + 1) * len(parts)]
        np.testing.assert_array_equal(_floats(block, range(2, 6)), pm.gains[w])
        np.testing.assert_array_equal(_floats(block, [6])[:, 0], pm.fitness[w])
    assert json.loads((out / "map.json").read_text())["best"] == {"10.0": pm.best(10.0), "20.0": pm.best(20.0)}


def _check_modes(out, m):
    model = _model_of(out, "modes.json")
    ana = modes.modes(m, model, shared_engine(), "analytic")
    head, rows = _csv(out / "modes.csv")
    assert head == ["index", "omega_analytic", "omega_lammps"]
    assert [int(r[0]) for r in rows] == list(range(60))
    got = _floats(rows, [1, 2])
    np.testing.assert_array_equal(got[:, 0], ana.omegas)
    # LAMMPS's dynamical matrix by central differences (test_analyses: 1e-4 relative in the modes)
    np.testing.assert_allclose(got[:, 1], got[:, 0], rtol=1e-3, atol=1e-3 * got[-1, 0])
    rec = json.loads((out / "modes.json").read_text())
    assert rec["max_abs_difference"] == np.abs(got[:, 0] - got[:, 1]).max()
    assert rec["omega_min"] == got[0, 0] and rec["omega_max"] == got[-1, 0]


def _check_robustness(out, m):
    model = _model_of(out, "robustness.json")
    rob = robustness.robustness(m, model, 10.0, [0.0, 20.0, 40.0], 2, make_engine("linear"), seed=0)
    head, rows = _csv(out / "robustness.csv")
    assert head == ["snr", "sigma", "trial", *GAINS, "fitness", "nandness", "failure"]
    assert [(float(r[0]), int(r[2])) for r in rows] == [(s, k) for s in (0.0, 20.0, 40.0) for k in (0, 1)]
    np.testing.assert_array_equal(_floats(rows, [1])[::2, 0], rob.sigmas)
    np.testing.assert_array_equal(_floats(rows, range(3, 7)), rob.gains.reshape(-1, 4))
    np.testing.assert_array_equal(_floats(rows, [7])[:, 0], rob.fitness.ravel())
    assert all(r[9] == "" for r in rows)
    # more noise, more spread between the two trials
    spread = np.abs(rob.gains[:, 0] - rob.gains[:, 1]).max(axis=1)
    assert spread[0] > spread[1] > spread[2] > 0


CHECK_DATA = {"response": _check_response, "sweep": _check_sweep, "map": _check_map, "modes": _check_modes,
              "robustness": _check_robustness}


CASES = [
    pytest.param("response", ["--steps", "2000"], ["response.png", "packing.png"],
                 ["response_signals.csv", "response_spectra.csv", "response.json"], marks=pytest.mark.lammps),
    ("sweep", ["--omegas", "2:30:2", "--engine", "linear"], ["sweep.png"], ["sweep.csv", "sweep.json"]),
    ("map", ["--omegas", "10", "20", "--engine", "linear"], ["map.png"], ["map.csv", "map.json"]),
    pytest.param("modes", ["--source", "both"], ["modes.png"], ["modes.csv", "modes.json"], marks=pytest.mark.lammps),
    ("robustness", ["--snr", "0:40:20", "--trials", "2", "--engine", "linear", "--steps", "2000"],
     ["robustness.png"], ["robustness.csv", "robustness.json"]),
]


@pytest.mark.parametrize("command, extra, images, data", CASES, ids=[c.values[0] if hasattr(c, "values") else c[0] for c in CASES])
def test_command_writes_png_and_data(best_file, tmp_path, capsys, command, extra, images, data):
    out = tmp_path / command
    assert cli.main([command, str(best_file), "--out", str(out), *extra]) == 0
    assert "wrote" in capsys.readouterr().out
    for name in images:
        _check_png(out / name)
    assert sorted(x.name for x in out.iterdir()) == sorted(images + data)
    CHECK_DATA[command](out, from_dict(json.loads(best_file.read_text())))


def test_pdf_on_request(best_file, tmp_path):
    out = tmp_path / "pdf"
    assert cli.main(["map", str(best_file), "--engine", "linear", "--format", "pdf", "--out", str(out)]) == 0
    assert (out / "map.pdf").read_bytes()[:5] == b"%PDF-"
    assert not (out / "map.png").exists()


def test_bad_map_input_writes_nothing(best_file, tmp_path, capsys):
    out = tmp_path / "none"
    assert cli.main(["map", str(best_file), "--omegas", "10", "20", "30", "--out", str(out)]) == 2
    assert "--omegas" in capsys.readouterr().err and not out.exists()


def test_packing_drawing_has_every_disk_and_port(tmp_path):
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle
    m = from_dict({"stiffness": list(np.linspace(1, 10, 30)), "input1": 29, "input2": 2})
    pos = m.lattice.positions()
    with figures.style():
        fig, ax = plt.subplots()
        figures.draw_packing(ax, m, pos)
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    filled = [c for c in circles if c.get_facecolor()[3] > 0]
    rings = [c for c in circles if c.get_facecolor()[3] == 0]
    # 30 disks plus the periodic images of the disks that cross the sides (x < R or x > Lx - R)
    r = m.lattice.diameter / 2
    images = sum(1 for x in pos[:, 0] if x < r or x > m.lattice.lx - r)
    assert len(filled) == 30 + images
    assert len(rings) >= 4  # source, two inputs, output
    letters = {t.get_text() for t in ax.texts}
    assert {"S", "A", "B", "O"} <= letters
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("source (#3)" in t for t in legend) and any("output (#27)" in t for t in legend)
    # stiffness shade: the stiffest disk is darker than the softest
    light = np.mean(filled[0].get_facecolor()[:3])
    dark = np.mean(filled[[i for i, c in enumerate(filled) if abs(c.center[0] - pos[29, 0]) < 1e-12
                           and abs(c.center[1] - pos[29, 1]) < 1e-12][0]].get_facecolor()[:3])
    assert dark < light
    plt.close(fig)
