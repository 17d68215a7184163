"""The lj contact matched at the relaxed separation (Model.lj_match = "relaxed"): its curvature is
the harmonic one at the lattice spacing, the rendered LAMMPS coefficients are the numpy law's, and
the linear engine agrees with MD in the linear regime."""
import json
import re
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from granwork.commands.evaluate import gains_from_dumps
from granwork.evaluation import evaluate, make_engine
from granwork.linear import packing as L
from granwork.md import render
from granwork.system.contact import law, wca_eps_per_k
from granwork.system.drive import full_scene
from granwork.system.geometry import D0, Lattice
from granwork.system.material import from_dict
from granwork.system.model import Model, model_for
from tests.test_lmp_executable import LMP


def test_default_is_the_touching_match():
    assert Model().lj_match == "touching" and law(Model(contact="lj")) == "lj"
    assert law(Model(contact="lj", lj_match="relaxed")) == "lj-relaxed"
    assert law(Model(contact="harmonic", lj_match="relaxed")) == "harmonic"


@pytest.mark.parametrize("rows, cols", [(5, 6), (10, 10)])
def test_relaxed_match_has_the_harmonic_curvature_at_the_lattice_spacing(rows, cols):
    d = Lattice(rows, cols).diameter
    for k in (1.0, 7.5):
        # pairs at r = D0 (cut D), walls at d = D0/2 (cut D/2)
        for r, cut in ((D0, d), (D0 / 2, d / 2)):
            _, _, d2_h = L._radial(np.array([r]), cut, k, "harmonic")
            _, _, d2_r = L._radial(np.array([r]), cut, k, "lj-relaxed", d)
            _, _, d2_t = L._radial(np.array([r]), cut, k, "lj", d)
            np.testing.assert_allclose(d2_r, d2_h, rtol=1e-12)
            assert d2_t[0] > 2.5 * d2_h[0]  # the touching match is ~2.8x stiffer there (5 x 6)
    # and by finite differences of the energy, independently of the closed-form E''
    h = 1e-7
    e = [L._radial(np.array([D0 + s * h]), d, 1.0, "lj-relaxed", d)[0][0] for s in (-1, 0, 1)]
    np.testing.assert_allclose((e[0] - 2 * e[1] + e[2]) / h ** 2, 1.0 / d ** 2, rtol=1e-5)


def test_rendered_epsilons_are_the_numpy_law(best_seed1):
    m = from_dict(best_seed1)
    model = model_for("published", contact="lj", lj_match="relaxed")
    text = render.system(m, model, full_scene([10.0]))
    c = wca_eps_per_k("lj-relaxed", m.lattice.diameter)
    layout = render.Layout.of(m)
    coeffs = re.findall(r"pair_coeff\s+(\d+) (\d+) (\S+)", text)
    assert len(coeffs) == len(layout.type_k) * (len(layout.type_k) + 1) // 2
    for a, b, eps in coeffs:
        kij = L.pair_stiffness(layout.type_k[int(a) - 1], layout.type_k[int(b) - 1], model.mixing)
        np.testing.assert_allclose(float(eps), kij * c, rtol=1e-12)
    # every wall epsilon is c k of a wall class (z-stacked copies: a bottom and a top class a fix)
    walls = re.findall(r"(?:wall/region \S+ lj126|ylo 0.0|yhi \S+) (\S+) \S+ \S+", text)
    ks = [k for k, _ in layout.wall_classes]
    assert all(any(float(e) / k == pytest.approx(c, rel=1e-12) for k in ks) for e in walls)
    assert all(any(float(e) / k == pytest.approx(c, rel=1e-12) for e in walls) for k in ks)
    touching = render.system(m, model_for("published", contact="lj"), full_scene([10.0]))
    assert touching != text and "/72" not in text


@pytest.mark.lammps
def test_linear_engine_agrees_with_md_in_the_linear_regime(best_seed1):
    m = from_dict(best_seed1)
    model = model_for(contact="lj", lj_match="relaxed", amplitude=1e-5, rounding=None)
    md = evaluate(m, model, [10.0])
    lin = evaluate(m, model, [10.0], make_engine("linear"))
    assert md.ok and lin.ok, (md.reason, lin.reason)
    g_md, g_lin = np.asarray(md.gains[10.0]), np.asarray(lin.gains[10.0])
    assert np.max(np.abs(g_lin - g_md) / np.maximum(g_md, 0.1)) < 1e-4  # measured 9.7e-6
    touching = evaluate(m, replace(model, lj_match="touching"), [10.0], make_engine("linear"))
    assert np.max(np.abs(np.asarray(touching.gains[10.0]) - g_lin)) > 1e-2  # a different material


@pytest.mark.lmp
def test_rendered_relaxed_lj_runs_with_lmp_and_gives_the_in_process_gains(tmp_path, best_seed1):
    mfile = tmp_path / "m.json"
    mfile.write_text(json.dumps(best_seed1))
    out = tmp_path / "inputs"
    subprocess.run([sys.executable, "-m", "granwork.cli", "render", str(mfile), "--out", str(out), "--omegas", "10",
                    "--fidelity", "published", "--contact", "lj", "--lj-match", "relaxed"],
                   check=True, capture_output=True)
    cases = sorted(out.glob("case_*.lmp"))
    assert len(cases) == 4 and "lj_match relaxed" in cases[0].read_text()
    for f in cases + [out / "relax.lmp"]:
        r = subprocess.run([LMP, "-in", f.name, "-log", "none", "-screen", "none"], cwd=out, capture_output=True)
        assert r.returncode == 0, r.stdout.decode()[-2000:]
    gains, model, omegas, _, _ = gains_from_dumps(out)
    assert model.contact == "lj" and model.lj_match == "relaxed"
    ev = evaluate(from_dict(best_seed1), model_for("published", contact="lj", lj_match="relaxed"), [10.0])
    assert np.max(np.abs(gains[10.0] / ev.gains[10.0] - 1)) <= 1e-9
