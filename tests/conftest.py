import contextlib
import json
import multiprocessing.context
import os

# before anything imports numpy: one BLAS thread, as granwork's own processes run (granwork/__init__.py)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import platform
import subprocess
from pathlib import Path

# platform caches uname's answer, which its first caller gets by running `uname -p`: h5py's import
# does it. Filled here, so a test does not fail the process guard only when it runs first.
platform.processor()

import pytest

# Everything the tests compare against lives in the repository (tests/data/README.md says where it
# comes from), so a fresh clone needs nothing beside it.
DATA = Path(__file__).resolve().parent / "data"


def reference(name: str):
    return json.loads((DATA / name).read_text())


@pytest.fixture(scope="session")
def best_seed1():
    """The best published seed-1 material (REFERENCE.md: G = 1.0355, 1.1536, 0.8584, 0.1533)."""
    return reference("single_nand_seed1.json")["materials"][0]


# ------------------------------------------------------------------ tiers
# `pytest -m "not lammps and not subprocess and not slow"` is the fast tier: pure Python and
# numpy, seconds in all. A test that starts LAMMPS (in this process or through the `lmp`
# executable) is marked `lammps`; one that starts another process is marked `subprocess`. The
# marks are the guard's contract: an unmarked test that drives LAMMPS or spawns a process fails.

# Whole modules of one tier; single tests elsewhere carry their own mark.
_MODULE_TIERS = {
    "test_cli": ("subprocess", "lammps"),  # every test runs the CLI in a new interpreter
    "test_evolve": ("subprocess", "lammps"),
    "test_reliability": ("subprocess", "lammps"),
    "test_summary": ("subprocess", "lammps"),
    "test_reference": ("lammps",),
    "test_memory": ("lammps",),
    "test_phase": ("lammps",),
    "test_gains_path": ("lammps",),
    "test_polish": ("lammps", "subprocess"),
    "test_runlock": ("subprocess", "lammps"),
    "test_material_model": ("subprocess", "lammps"),
    "test_bench_loop": ("subprocess",),  # platform.processor() runs uname
    "test_ranks": ("subprocess", "lammps"),
    "test_walls": ("lammps",),
    "test_api": ("subprocess",),  # an in-process evolve: platform.processor runs uname
    "test_error_estimate": ("lammps",),
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        marks = set(_MODULE_TIERS.get(item.module.__name__, ()))
        if "engine" in item.fixturenames:  # the modules' LammpsEngine fixture
            marks.add("lammps")
        params = getattr(item, "callspec", None)
        if params is not None and "lammps" in params.params.values():  # engine_name="lammps"
            marks.add("lammps")
        if item.get_closest_marker("lmp"):
            marks |= {"lammps", "subprocess"}
        for name in marks:
            item.add_marker(getattr(pytest.mark, name))


def _forbid(what):
    def refuse(*_args, **_kwargs):
        # pytest.fail raises a BaseException: the engines' `except Exception` recovery cannot hide it
        pytest.fail(f"this test {what}: mark it (pytest.mark.lammps / pytest.mark.subprocess)", pytrace=False)
    return refuse


@contextlib.contextmanager
def _tier_guard(item):
    marks = {m.name for m in item.iter_markers()}
    with pytest.MonkeyPatch.context() as mp:
        if "lammps" not in marks:
            import lammps
            # every use of LAMMPS, a new instance or one made by an earlier test, goes through these
            for name in ("__init__", "command", "commands_string", "file"):
                mp.setattr(lammps.lammps, name, _forbid("uses LAMMPS"))
        if "subprocess" not in marks:
            mp.setattr(subprocess.Popen, "__init__", _forbid("starts a subprocess"))
            mp.setattr(os, "fork", _forbid("forks"))  # multiprocessing's fork start, os.fork
            mp.setattr(multiprocessing.context.BaseContext, "Pool", _forbid("starts worker processes"))
        yield


# setup too: a module-scoped fixture that starts processes is set up inside the first test's setup
@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item):
    with _tier_guard(item):
        yield


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    with _tier_guard(item):
        yield
