"""Every figure command writes a real image from a small input; the packing drawing is complete."""
from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from granwork import cli, figures
from granwork.material import from_dict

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


CASES = [
    ("response", ["--steps", "2000"], ["response.png", "packing.png"],
     ["response_signals.csv", "response_spectra.csv", "response.json"]),
    ("sweep", ["--omegas", "2:30:2", "--engine", "linear"], ["sweep.png"], ["sweep.csv", "sweep.json"]),
    ("map", ["--omegas", "10", "20", "--engine", "linear"], ["map.png"], ["map.csv", "map.json"]),
    ("modes", ["--source", "both"], ["modes.png"], ["modes.csv", "modes.json"]),
    ("robustness", ["--snr", "0:40:20", "--trials", "2", "--engine", "linear", "--steps", "2000"],
     ["robustness.png"], ["robustness.csv", "robustness.json"]),
]


@pytest.mark.parametrize("command, extra, images, data", CASES, ids=[c[0] for c in CASES])
def test_command_writes_png_and_data(best_file, tmp_path, capsys, command, extra, images, data):
    out = tmp_path / command
    assert cli.main([command, str(best_file), "--out", str(out), *extra]) == 0
    assert "wrote" in capsys.readouterr().out
    for name in images:
        _check_png(out / name)
    for name in data:
        assert (out / name).stat().st_size > 100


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
