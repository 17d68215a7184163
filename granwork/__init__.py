"""granwork: granular metamaterials that compute, designed by evolution and simulated with LAMMPS.

The stable Python interface (see the README, "Python"); names load on first use, so
``import granwork`` stays cheap:

* materials and models: ``material``, ``load_material``, ``load_materials``, ``Material``,
  ``Model``, ``model_for``, ``FIDELITIES``
* evaluation: ``evaluate``, ``evaluate_simultaneous``, ``make_engine``, ``Evaluation``,
  ``gate_fitness``, ``nandness``, ``CASES``, ``GATES``
* analyses: ``response``, ``sweep``, ``particle_map``, ``robustness``, ``modes``
* evolution: ``evolve``, ``open_run``; figures: ``plot_fitness``, ``plot_pareto``, ``plot_clades``
* errors: ``InputError``, ``SimulationFailed``
"""

import os as _os

__version__ = "0.1.0"

# granwork's matrices are small (tens to a few thousand DOFs), where a multi-threaded BLAS only
# adds synchronisation, and on a machine whose cores are busy with other ranks or workers it
# thrashes: a 194-DOF complex solve took 31.6 ms with OpenBLAS's threads and 1.1 ms with one, on
# a loaded 2-core machine. So one thread unless the user chose otherwise; it takes effect when
# granwork is imported before numpy (the command line, worker processes, MPI ranks).
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

_EXPORTS = {
    "material": "granwork.api", "load_material": "granwork.api", "evolve": "granwork.api",
    "open_run": "granwork.api",
    "load_materials": "granwork.system.material", "Material": "granwork.system.material",
    "Model": "granwork.system.model", "model_for": "granwork.system.model", "FIDELITIES": "granwork.system.model",
    "evaluate": "granwork.evaluation", "evaluate_simultaneous": "granwork.evaluation",
    "make_engine": "granwork.evaluation", "Evaluation": "granwork.evaluation",
    "gate_fitness": "granwork.measure.score", "nandness": "granwork.measure.score",
    "CASES": "granwork.measure.score", "GATES": "granwork.measure.score",
    "response": "granwork.analysis.response", "sweep": "granwork.analysis.sweep",
    "particle_map": "granwork.analysis.particle_map", "robustness": "granwork.analysis.robustness",
    "modes": "granwork.analysis.modes",
    "plot_fitness": ("granwork.figures.evolution", "fitness"),
    "plot_pareto": ("granwork.figures.evolution", "pareto"),
    "plot_clades": ("granwork.figures.evolution", "clades"),
    "InputError": "granwork.errors", "SimulationFailed": "granwork.errors",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'granwork' has no attribute {name!r}")
    import importlib
    target = _EXPORTS[name]
    module, attr = target if isinstance(target, tuple) else (target, name)
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value
