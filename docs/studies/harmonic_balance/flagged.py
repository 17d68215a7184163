"""python flagged.py SEED [N]: how many of N (default 50) random 5 x 6 materials
(bench.speed.random_materials, numpy.random.default_rng(SEED)) have a default-fidelity error estimate
above 1e-3 ... 0.5 at omega 10 and at omega 20, from one run each (rerun_above off): the share a
random population would have run again by ``Model.rerun_above``, and the largest estimates."""
import sys
from dataclasses import replace

import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py), as the command line has
import numpy as np
from granwork.bench import speed as bench
from granwork.evaluation import evaluate, make_engine
from granwork.system.model import model_for

mats = bench.random_materials(int(sys.argv[2]) if len(sys.argv) > 2 else 50, np.random.default_rng(int(sys.argv[1])))
eng = make_engine("lammps")
mod = replace(model_for("accurate"), rerun_above=None)
for omega in (10.0, 20.0):
    est = np.array([ev.error_estimate[omega] if ev.ok else np.nan
                    for ev in (evaluate(m, mod, [omega], eng) for m in mats)])
    print(f"omega {omega:g}: failed {int(np.isnan(est).sum())} "
          + " ".join(f">{t:g}: {int(np.sum(est > t))}" for t in (1e-3, 1e-2, 0.02, 0.05, 0.1, 0.5))
          + f"; largest {np.sort(est[~np.isnan(est)])[-6:].round(4)}")
