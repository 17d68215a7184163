"""One evaluation on all MPI ranks against the same on one rank (``mpiexec -n K granwork bench ranks``).

LAMMPS's domain decomposition sums forces in another order on K ranks, so FIRE stops at another
point inside its tolerance and the driven run rounds differently. The table says how far apart the
packings and the gains end, in the accuracy measure |dG| / max(G, 0.1), with and without the
Newton refinement of the relaxation (model ``relax_newton``), and what each costs.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from granwork.bench.speed import random_materials
from granwork.evaluation import evaluate
from granwork.md.engine import LammpsEngine
from granwork.system.model import Model


def compare(model: Model, side: int, omega: float, seed: int, comm) -> list[dict]:
    """Rows (rank 0 only; the others return []): per refinement setting, the largest position and
    gain differences between ``comm``'s ranks and one rank, and both wall times."""
    m = random_materials(1, np.random.default_rng(seed), side, side)[0]
    rank = comm.Get_rank()
    rows = []
    for newton in (False, True):
        mod = replace(model, relax_newton=newton)
        many = LammpsEngine(comm)
        t0 = time.perf_counter()
        ev_many = evaluate(m, mod, [omega], many)
        t_many = time.perf_counter() - t0
        pk_many = many.relax(m, mod)
        many.close()
        if rank == 0:
            one = LammpsEngine()
            t0 = time.perf_counter()
            ev_one = evaluate(m, mod, [omega], one)
            t_one = time.perf_counter() - t0
            pk_one = one.relax(m, mod)
            one.close()
            ga, gb = ev_many.gains[omega], ev_one.gains[omega]
            rows.append({"side": side, "atoms_per_copy": m.n, "ranks": comm.Get_size(), "relax_newton": newton,
                         "position_difference": float(np.max(np.abs(pk_many.relaxed - pk_one.relaxed))),
                         "gain_error": float(np.max(np.abs(ga - gb) / np.maximum(gb, 0.1))),
                         "gain_relative": float(np.max(np.abs(ga / gb - 1))),
                         "seconds_ranks": t_many, "seconds_one": t_one})
        comm.Barrier()
    return rows
