"""Figures of evolution runs (the paper's Figs. 4a, 4b and 10), from ``runstore.Run`` objects.

Every function takes runs, draws one figure and returns it; ``save`` writes PNG (or PDF).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from granwork.evolution.afpo import knee, pareto_front


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _ok(values: np.ndarray) -> np.ndarray:
    from granwork.measure.score import WORST
    v = np.asarray(values, dtype=float).copy()
    v[v >= WORST] = np.nan
    return v


def fitness(runs, title: str | None = None):
    """Best and mean of every objective per generation (Fig. 4a); several runs: mean and spread."""
    plt = _plt()
    labels = runs[0].objectives
    fig, axes = plt.subplots(1, len(labels), figsize=(5.2 * len(labels), 3.8), squeeze=False)
    for j, lab in enumerate(labels):
        ax = axes[0, j]
        n = min(len(r.best) for r in runs)
        gens = np.arange(n)
        best = np.array([_ok(r.best[:n, j]) for r in runs])
        mean = np.array([_ok(r.mean[:n, j]) for r in runs])
        if len(runs) == 1:
            ax.plot(gens, best[0], color="C0", lw=1.6, label="best")
            ax.plot(gens, mean[0], color="C1", lw=1.2, label="population mean")
        else:
            for b in best:
                ax.plot(gens, b, color="C0", lw=0.5, alpha=0.35)
            mb, sb = np.nanmean(best, axis=0), np.nanstd(best, axis=0)
            mm, sm = np.nanmean(mean, axis=0), np.nanstd(mean, axis=0)
            ax.plot(gens, mb, color="C0", lw=1.8, label=f"best (mean of {len(runs)} runs)")
            ax.fill_between(gens, mb - sb, mb + sb, color="C0", alpha=0.2, label="best ± 1 s.d.")
            ax.plot(gens, mm, color="C1", lw=1.4, label="population mean (mean of runs)")
            ax.fill_between(gens, mm - sm, mm + sm, color="C1", alpha=0.15, label="mean ± 1 s.d.")
        ax.set_xlabel("generation")
        ax.set_ylabel(f"fitness F ({lab}, lower is better)")
        ax.set_xlim(0, max(n - 1, 1))
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    names = ", ".join(r.name for r in runs)
    if len(names) > 50:  # a long list of runs would run off the figure
        names = f"{len(runs)} runs ({runs[0].name} ... {runs[-1].name})"
    fig.suptitle(title or f"fitness per generation: {names}", fontsize=10)
    fig.tight_layout()
    return fig


def compare(runs, title: str | None = None):
    """The runs beside each other (e.g. memetic and plain AFPO of one seed): each run's best and
    population mean of every objective per generation, one colour per run."""
    plt = _plt()
    labels = runs[0].objectives
    fig, axes = plt.subplots(1, len(labels), figsize=(5.2 * len(labels), 3.8), squeeze=False)
    for j, lab in enumerate(labels):
        ax = axes[0, j]
        for c, r in enumerate(runs):
            gens = np.arange(len(r.best))
            ax.plot(gens, _ok(r.best[:, j]), color=f"C{c}", lw=1.6, label=f"{r.name}: best")
            ax.plot(gens, _ok(r.mean[:, j]), color=f"C{c}", lw=0.9, ls="--", alpha=0.7, label=f"{r.name}: mean")
        ax.set_xlabel("generation")
        ax.set_ylabel(f"fitness F ({lab}, lower is better)")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title or "runs compared: " + " | ".join(r.name for r in runs), fontsize=10)
    fig.tight_layout()
    return fig


def clades(run, objective: int = 0):
    """The best member of every clade per generation, with extinctions (Fig. 4b)."""
    plt = _plt()
    ind = run.ind
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    sel = ind["selected"] == 1
    gen, clade, val = ind["generation"][sel], ind["clade"][sel], _ok(ind["objectives"][sel, objective])
    last = run.generations_done
    alive_at_end = set(clade[gen == last].tolist())
    order = np.lexsort((gen, clade))
    gen, clade, val = gen[order], clade[order], val[order]
    starts = np.flatnonzero(np.r_[True, clade[1:] != clade[:-1]])
    ends = np.r_[starts[1:], len(clade)]
    colour = 0
    extinct_drawn = survivor_drawn = False
    for s, e in zip(starts, ends):
        c = int(clade[s])
        g, v = gen[s:e], val[s:e]
        ug = np.unique(g)
        best = np.array([np.nanmin(v[g == x]) if np.any(np.isfinite(v[g == x])) else np.nan for x in ug])
        if c in alive_at_end:
            ax.plot(ug, best, lw=1.6, color=f"C{colour % 10}", label=f"clade {c} (alive)" if colour < 8 else None)
            colour += 1
            survivor_drawn = True
        else:
            ax.plot(ug, best, lw=0.7, color="0.6", alpha=0.7)
            ax.plot(ug[-1], best[-1], "x", color="0.35", ms=4,
                    label=None if extinct_drawn else "extinction (last generation of a clade)")
            extinct_drawn = True
    ax.set_xlabel("generation")
    ax.set_ylabel(f"best fitness in the clade ({run.objectives[objective]})")
    ax.set_title(f"{run.name}: clades (lineages from one random newcomer); grey: extinct", fontsize=10)
    ax.set_xlim(0, max(last, 1))
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    if survivor_drawn or extinct_drawn:
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return fig


def stages(run) -> list[int]:
    """Three generations to show: early, middle and last."""
    last = run.generations_done
    return sorted({max(0, round(last * 0.1)), round(last / 2), last})


def pareto(run):
    """Pareto fronts at three stages with the knee (Fig. 10); one objective: the age-fitness front."""
    plt = _plt()
    gens = stages(run)
    fig, ax = plt.subplots(figsize=(6.2, 4.8))
    ind = run.ind
    k = len(run.objectives)
    for c, g in enumerate(gens):
        rows = run.rows(g)
        objs = _ok(ind["objectives"][rows])
        ok = np.all(np.isfinite(objs), axis=1)
        rows, objs = rows[ok], objs[ok]
        colour = f"C{c}"
        if k >= 2:
            ax.scatter(objs[:, 0], objs[:, 1], s=10, color=colour, alpha=0.25)
            front = pareto_front(objs[:, :2], ind["id"][rows])
            f = objs[front][np.argsort(objs[front][:, 0])]
            ax.plot(f[:, 0], f[:, 1], "o-", color=colour, ms=4, lw=1.2, label=f"generation {g} front")
            kn = f[knee(f)]
            ax.plot(kn[0], kn[1], "*", color=colour, ms=15, mec="k", label=f"generation {g} knee")
        else:
            age = ind["age"][rows]
            ax.scatter(age, objs[:, 0], s=10, color=colour, alpha=0.3)
            front = pareto_front(np.column_stack([age, objs[:, 0]]), ind["id"][rows])
            f = np.column_stack([age[front], objs[front, 0]])
            f = f[np.argsort(f[:, 0])]
            ax.step(f[:, 0], f[:, 1], where="post", color=colour, lw=1.2)
            ax.plot(f[:, 0], f[:, 1], "o", color=colour, ms=4, label=f"generation {g} age-fitness front")
    if k >= 2:
        ax.set_xlabel(f"fitness {run.objectives[0]} (lower is better)")
        ax.set_ylabel(f"fitness {run.objectives[1]} (lower is better)")
        title = f"{run.name}: Pareto fronts of the population (knee: nearest the normalised utopia point)"
    else:
        ax.set_xlabel("age (generations)")
        ax.set_ylabel(f"fitness {run.objectives[0]} (lower is better)")
        title = f"{run.name}: AFPO age-fitness fronts"
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def save(fig, path: Path, formats=("png",)) -> list[Path]:
    out = []
    for fmt in formats:
        p = path.with_suffix("." + fmt)
        fig.savefig(p, dpi=150)
        out.append(p)
    _plt().close(fig)
    return out
