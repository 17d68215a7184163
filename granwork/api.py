"""The Python interface, for notebooks: everything the command line does, without it.

    import granwork
    m = granwork.load_material("best.json")          # or granwork.material(stiffness=[...], input1=4, input2=11)
    ev = granwork.evaluate(m, granwork.model_for("published"))
    ev.gains[10.0], ev.fitness(10.0)
    run = granwork.evolve("runs/nb", population=10, generations=5, engine="linear", seed=1)
    run.best_objectives; granwork.plot_fitness([run])

Bad input raises ``granwork.InputError`` (one line naming the field), as the CLI reports it.
"""
from __future__ import annotations

from pathlib import Path

from granwork.errors import InputError
from granwork.system.material import Material, from_dict, load_materials


def material(**fields) -> Material:
    """A material from the fields of a material file (``stiffness``, ``input1``, ``input2``, ...)."""
    return from_dict(fields)


def load_material(path: str | Path) -> Material:
    """The material of a material file (a batch file must hold exactly one)."""
    ms, batch = load_materials(path)
    if batch and len(ms) != 1:
        raise InputError(str(path), f"holds {len(ms)} materials; use granwork.load_materials for a batch")
    return ms[0]


def evolve(out: str | Path, experiment: str | None = None, **options):
    """Run ``granwork evolve`` into the folder ``out`` and return the run (``open_run(out)``).

    ``experiment``: an experiment file or the name of a shipped one (default ``single_nand``);
    ``options``: the command's long options, e.g. ``population=10, generations=5,
    engine="linear", seed=1, objectives="nand@10,nand@20", quiet=True``. The run is the same
    as the command line's, folder and run.h5 included.
    """
    from granwork import cli
    argv = ["evolve"] + ([str(experiment)] if experiment else []) + ["--out", str(out)]
    for key, value in options.items():
        flag = "--" + key.replace("_", "-")
        if value is True:
            argv.append(flag)
        elif value is not False and value is not None:
            argv += [flag, str(value)]
    try:
        code = cli.run_command(argv)
    except SystemExit:  # argparse refused an option (its message is on stderr)
        raise InputError("evolve", f"bad options {options} (see granwork evolve --help)") from None
    if code != 0:
        raise RuntimeError(f"granwork evolve stopped with exit status {code} (see {out}/evolve.log)")
    return open_run(out)


def open_run(path: str | Path):
    """An evolution run (folder or its run.h5) read into memory (``granwork.evolution.runstore.Run``)."""
    from granwork.commands.common import open_run as _open
    return _open(str(path))
