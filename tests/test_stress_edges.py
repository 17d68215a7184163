"""Stress tests of every evaluation's ``error_estimate`` at the edges of the model (issue 12, "Stress
the edges"): damping B = 0.1 and 10, drive amplitudes at which contacts open everywhere, omega = 1 and
near the top of the spectrum, on the published seed-1 material and one random material.

Each case evaluates at the default fidelity and compares with a converged reference computed here:
``model_for("converged")`` with the same field, settled 16 / rate time units (at least the preset's 28;
rate the slowest decay rate of the damped packing, B/2m when underdamped: 320 time units at B = 0.1, so
a from-rest transient of size G is below 1e-5 of it even at the 0.7 margin that opening contacts
decay at) and recording at least four periods. The reference is checked against a second one at
D/320, settled 1.5 times longer. The error is the benchmark's |G - G_ref| / max(G_ref, 0.1), worst
over the four cases. A case passes when the estimate bounds the true error plus the references'
disagreement, or when the evaluation is refused (``validate``) or fails with a reason.

``pytest tests/test_stress_edges.py -m slow -q -s`` prints the table (about 3 minutes).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import replace

import numpy as np
import pytest

from conftest import DATA

pytestmark = [pytest.mark.slow, pytest.mark.lammps]

REF_AGREEMENT = 1e-4  # the two references' worst disagreement (measured <= 1.7e-5 on these cases)

# (name, model fields, omega: a number or a fraction of the top frequency, must it evaluate?)
# Cases in the linear regime (opening ratio < 1) have no reason to be refused: a failure there is a bug.
# At amplitude 3e-2 (28% of D) disks leave the packing: the run fails, which is the outcome asked for.
CASES = [
    ("damping 0.1", dict(damping=0.1), 10.0, False),
    ("damping 10", dict(damping=10.0), 10.0, True),
    ("damping 0.1, omega 1", dict(damping=0.1), 1.0, True),  # slow transient, drive far below the lowest mode
    ("amplitude 1e-2", dict(amplitude=1e-2), 10.0, False),
    ("amplitude 3e-2", dict(amplitude=3e-2), 10.0, False),
    ("omega 1", {}, 1.0, True),
    ("omega 0.9 top", {}, ("top", 0.9), True),
    ("omega 0.98 top", {}, ("top", 0.98), True),
]

_ROWS: list[tuple] = []


def _materials():
    from granwork.bench.speed import random_materials
    from granwork.system.material import from_dict
    published = from_dict(json.loads((DATA / "single_nand_seed1.json").read_text())["materials"][0])
    return {"seed1": published, "random5": random_materials(1, np.random.default_rng(5))[0]}


@pytest.fixture(scope="module")
def materials():
    return _materials()


@pytest.fixture(scope="module", autouse=True)
def table():
    yield
    if _ROWS:
        print("\n| material | case | omega | true error | estimate | outcome | seconds (eval) | seconds (refs) |")
        print("|---|---|---|---|---|---|---|---|")
        for r in _ROWS:
            print("| " + " | ".join(r) + " |")


@pytest.mark.parametrize("mat", ["seed1", "random5"])
@pytest.mark.parametrize("name,fields,omega,must_evaluate", CASES, ids=[c[0] for c in CASES])
def test_estimate_is_honest_or_refused(materials, mat, name, fields, omega, must_evaluate):
    from granwork.adaptive import analyse
    from granwork.errors import InputError
    from granwork.evaluation import evaluate, make_engine
    from granwork.measure import errors
    from granwork.system.model import model_for, top_frequency, validate

    m = materials[mat]
    model = replace(model_for(), **fields)
    if isinstance(omega, tuple):
        omega = omega[1] * top_frequency(m.lattice, model.mixing, model.contact, model.mass)
    eng = make_engine("lammps")
    t0 = time.perf_counter()
    try:
        validate(model, m.lattice, [omega])
    except InputError as err:
        _ROWS.append((mat, name, f"{omega:.4g}", "-", "-", f"refused: {err}", f"{time.perf_counter() - t0:.2f}", "-"))
        assert str(err) and not must_evaluate
        return
    ev = evaluate(m, model, [omega], eng)
    seconds = time.perf_counter() - t0
    if not ev.ok:
        _ROWS.append((mat, name, f"{omega:.4g}", "-", "-", f"failed: {ev.reason}", f"{seconds:.2f}", "-"))
        assert ev.reason and not must_evaluate
        return

    rate = analyse(m, model, ev.relaxed, [omega]).rate
    settle = max(28.0, 16.0 / rate)
    record = max(12.0, 4 * 2 * math.pi / omega)
    t1 = time.perf_counter()
    ref = evaluate(m, replace(model_for("converged", settle=settle, record=record), **fields), [omega], eng)
    check = evaluate(m, replace(model_for("converged", settle=1.5 * settle, record=record, dt_ratio=320.0),
                                **fields), [omega], eng)
    ref_seconds = time.perf_counter() - t1
    assert ref.ok and check.ok, (ref.reason, check.reason)
    g_ref = ref.gains[omega]
    agreement = errors.relative(check.gains[omega], g_ref, g_ref)
    err = errors.relative(ev.gains[omega], g_ref, g_ref)
    est = ev.error_estimate[omega]
    honest = est >= err + agreement
    _ROWS.append((mat, name, f"{omega:.4g}", f"{err:.3g}", f"{est:.3g}",
                  f"{'honest' if honest else 'NOT HONEST'} ({est / max(err, 1e-300):.3g}x; refs agree {agreement:.2g})",
                  f"{seconds:.2f}", f"{ref_seconds:.1f}"))
    assert agreement <= REF_AGREEMENT, f"the reference is not converged: {agreement:.3g}"
    assert honest, f"{mat} {name}: estimate {est:.3g} below the true error {err:.3g} (+ {agreement:.2g})"
