"""Fabrication tolerance: a material's F when every stiffness is off by N(0, sigma).

For each sigma, ``trials`` perturbations delta ``[trials, n]`` are drawn from their own stream
(``default_rng([seed, round(sigma * 1e6)])``, so a sigma's samples do not depend on the other
sigmas asked for), each material ``clip(k + delta, 1, 10)`` is scored (the published F: the worst
objective's max error on gains rounded as the model says) by the linear engine, or by MD with
``engine = "lammps"``; with the linear engine the first ``md_check`` trials of every sigma are
scored by MD as well and both are reported, so the linear engine's error is measured, not assumed
(``md_check = 0``: no MD at all, the nominal MD F is None).
"""
from __future__ import annotations

import numpy as np

from granwork.design.polish import _Problem
from granwork.system.material import K_MAX, K_MIN, Material
from granwork.system.model import Model

QUANTILES = (0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0)


def samples(n: int, sigma: float, trials: int, seed: int) -> np.ndarray:
    """The perturbations ``[trials, n]`` of one sigma (module docstring)."""
    return np.random.default_rng([seed, int(round(sigma * 1e6))]).normal(0.0, sigma, size=(trials, n))


def _f(score) -> float:
    return float(np.max(score.published))


def tolerance(material: Material, model: Model, objectives, sigmas, trials: int = 100, seed: int = 0,
              engine: str = "linear", md_check: int = 10, md_engine=None, linear_engine=None) -> dict:
    """``{"engine", "nominal": {"linear", "md"}, "sigmas": [{"sigma", "F" [trials], "quantiles",
    "mean", "md_check": {"trials", "md_F", "linear_F", "max_abs_diff"} | None}]}`` (module docstring)."""
    if engine not in ("linear", "lammps"):
        raise ValueError(f"engine must be linear or lammps, got {engine!r}")
    p = _Problem(material, model, objectives, md_engine, linear_engine)
    k = material.k.copy()

    def lin(kk):
        return _f(p.score(p.linear_gains(kk, False)[0]))

    def md(kk):
        return _f(p.score(p.md_gains(kk)))

    score = md if engine == "lammps" else lin
    out = {"engine": engine, "trials": trials, "seed": seed,
           "nominal": {"linear": lin(k), "md": md(k) if engine == "lammps" or md_check else None}, "sigmas": []}
    for sigma in sigmas:
        ks = np.clip(k + samples(len(k), sigma, trials, seed), K_MIN, K_MAX)
        f = np.array([score(row) for row in ks])
        row = {"sigma": float(sigma), "F": f.tolist(), "mean": float(f.mean()),
               "quantiles": {f"{q:g}": float(np.quantile(f, q)) for q in QUANTILES}, "md_check": None}
        if engine == "linear" and md_check:
            m = min(md_check, trials)
            md_f = np.array([md(r) for r in ks[:m]])
            row["md_check"] = {"trials": m, "md_F": md_f.tolist(), "linear_F": f[:m].tolist(),
                               "max_abs_diff": float(np.abs(md_f - f[:m]).max())}
        out["sigmas"].append(row)
    return out
