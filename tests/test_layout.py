"""The package's shape: imports flow one way (no cycle, even through imports inside functions),
and every package under granwork/ ships in the wheel."""
from __future__ import annotations

import ast
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PKG = ROOT / "granwork"


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in PKG.rglob("*.py")}


def _imports(path: Path, name: str, known: set[str]) -> set[str]:
    """granwork modules imported anywhere in the file (module level and inside functions)."""
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(pkg.split(".")[: len(pkg.split(".")) - node.level + 1] + ([base] if base else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name and t != "granwork":
                out.add(t)
    return out


def test_no_import_cycle():
    mods = _modules()
    known = set(mods)
    graph = {n: _imports(p, n, known) for n, p in mods.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for d in sorted(graph[n]):
            if state.get(d) == 1:
                cycle = stack[stack.index(d):] + [d]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)


def test_the_stages_import_downstream_only():
    """system <- linear <- md <- measure <- evaluation: no stage imports a later one."""
    order = ["granwork.system", "granwork.linear", "granwork.md", "granwork.measure", "granwork.evaluation"]
    mods = _modules()
    known = set(mods)

    def stage(n):
        for i, s in enumerate(order):
            if n == s or n.startswith(s + "."):
                return i
        return None

    for n, p in mods.items():
        i = stage(n)
        if i is None:
            continue
        for d in _imports(p, n, known):
            j = stage(d)
            # one edge up, no cycle: the model's dt check needs the stiffest packing's top
            # frequency, which only the linear model's Hessian gives
            # and a material file names the objectives it was scored on (GATE@OMEGA labels)
            allowed = (n, d) in {("granwork.system.model", "granwork.linear.packing"),
                                 ("granwork.system.provenance", "granwork.measure.objectives")}
            assert j is None or j <= i or allowed, f"{n} (stage {order[i]}) imports {d} (a later stage)"
            assert j is not None or not d.startswith("granwork.commands"), f"{n} imports the CLI ({d})"


def test_every_package_ships():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {_module_name(p.parent / "__init__.py") for p in PKG.rglob("__init__.py")}
    assert found <= listed, f"packages missing from pyproject.toml: {sorted(found - listed)}"
    assert {"granwork.lammps_templates", "granwork.experiments"} <= listed


def test_templates_and_experiments_are_found_as_resources():
    from granwork import resources
    names = {p.name for p in resources.templates().iterdir()}
    assert {"system.lmp", "relax.lmp", "case.lmp", "dump.lmp", "warm_start.lmp"} <= names
    assert "single_nand" in resources.experiment_names()
    assert resources.experiment_names() == sorted(p.stem for p in (ROOT / "experiments").glob("*.toml"))


def test_nothing_reads_outside_the_repository():
    """A clean clone has no shared/ folder beside it: no test or module may name one."""
    bad = ("../shared", "shared/reference", "GRANWORK_SHARED", "/work/")
    for path in list(PKG.rglob("*.py")) + list((ROOT / "tests").glob("*.py")):
        if path.name == "test_layout.py":
            continue
        text = path.read_text()
        for b in bad:
            assert b not in text, f"{path.relative_to(ROOT)} names {b!r}"
