"""Files the package reads at run time: the LAMMPS templates and the experiment files.

Both live at the top of the repository (``lammps_templates/``, ``experiments/``) and ship inside
the wheel as the packages ``granwork.lammps_templates`` and ``granwork.experiments``
(pyproject.toml maps the folders), so they are found the same way from a checkout, an editable
install and a wheel.
"""
from __future__ import annotations

import os
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path


def templates() -> Traversable:
    """The folder of LAMMPS templates; ``GRANWORK_TEMPLATES`` overrides it (to try edited templates)."""
    override = os.environ.get("GRANWORK_TEMPLATES")
    if override:
        return Path(override)
    return resources.files("granwork.lammps_templates")


def experiments() -> Traversable:
    """The folder of the experiment files shipped with the package."""
    return resources.files("granwork.experiments")


def experiment_names() -> list[str]:
    return sorted(p.name[:-5] for p in experiments().iterdir() if p.name.endswith(".toml"))
