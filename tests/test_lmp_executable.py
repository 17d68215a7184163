"""A rendered input runs unchanged with the lmp executable and gives the in-process numbers."""
import json
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from granwork.commands.evaluate import gains_from_dumps
from granwork.evaluation import evaluate
from granwork.system.material import from_dict
from granwork.system.model import model_for

LMP = shutil.which("lmp") or str(Path(sys.executable).parent / "lmp")


@pytest.mark.lmp
@pytest.mark.parametrize("fidelity, newton", [("published", False), ("accurate", False), ("published", True)])
def test_rendered_inputs_with_lmp_equal_in_process(tmp_path, best_seed1, fidelity, newton):
    mfile = tmp_path / "m.json"
    mfile.write_text(json.dumps(best_seed1))
    out = tmp_path / "inputs"
    subprocess.run([sys.executable, "-m", "granwork.cli", "render", str(mfile), "--out", str(out),
                    "--omegas", "10", "20", "--fidelity", fidelity] + ["--relax-newton"] * newton,
                   check=True, capture_output=True)
    cases = sorted(out.glob("case_*.lmp"))
    assert len(cases) == 8 and (out / "relax.lmp").exists()
    for f in cases + [out / "relax.lmp"]:
        r = subprocess.run([LMP, "-in", f.name, "-log", "none", "-screen", "none"], cwd=out, capture_output=True)
        assert r.returncode == 0, r.stdout.decode()[-2000:]
    assert (out / "relaxed.dump").exists()
    gains, model, omegas, _, _ = gains_from_dumps(out)
    assert model.relax_newton == newton and ("# ---- refined relaxation" in cases[0].read_text()) == newton
    ev = evaluate(from_dict(best_seed1), replace(model_for(fidelity), relax_newton=newton), [10.0, 20.0])
    for w in (10.0, 20.0):
        assert np.max(np.abs(gains[w] / ev.gains[w] - 1)) <= 1e-9


@pytest.mark.lmp
def test_rendered_orbit_start_with_lmp_equals_in_process(tmp_path):
    # a material whose contacts open: its inputs start on the nonlinear orbit (set atom lines) and
    # --from-dumps adds the orbit's correction, as in-process
    data = json.loads((Path(__file__).parent / "data" / "hb_opening_truth.json").read_text())
    mfile = tmp_path / "m.json"
    mfile.write_text(json.dumps(data["material"]))
    out = tmp_path / "inputs"
    subprocess.run([sys.executable, "-m", "granwork.cli", "render", str(mfile), "--out", str(out),
                    "--omegas", "20", "--fidelity", "accurate"], check=True, capture_output=True)
    cases = sorted(out.glob("case_*.lmp"))
    assert "periodic orbit" in cases[0].read_text()
    for f in cases + [out / "relax.lmp"]:
        r = subprocess.run([LMP, "-in", f.name, "-log", "none", "-screen", "none"], cwd=out, capture_output=True)
        assert r.returncode == 0, r.stdout.decode()[-2000:]
    gains, model, omegas, _, _ = gains_from_dumps(out)
    assert model.orbit_start == "opening"
    ev = evaluate(from_dict(data["material"]), model_for("accurate"), [20.0])
    assert np.max(np.abs(gains[20.0] / ev.gains[20.0] - 1)) <= 1e-9


@pytest.mark.subprocess
def test_from_dumps_refuses_a_render_of_other_orbit_harmonics(tmp_path, best_seed1):
    # inputs rendered before the orbit start had 8 harmonics (no field: 4) start on other orbits
    # than this version's correction would assume: refused in one line, before reading a dump
    from granwork.errors import InputError
    from granwork.linear import orbit
    mfile = tmp_path / "m.json"
    mfile.write_text(json.dumps(best_seed1))
    out = tmp_path / "inputs"
    subprocess.run([sys.executable, "-m", "granwork.cli", "render", str(mfile), "--out", str(out),
                    "--omegas", "10"], check=True, capture_output=True)
    record = json.loads((out / "granwork.json").read_text())
    assert record["orbit_harmonics"] == orbit.START_HARMONICS
    del record["orbit_harmonics"]
    (out / "granwork.json").write_text(json.dumps(record))
    with pytest.raises(InputError, match="4 harmonics in the orbit start"):
        gains_from_dumps(out)
