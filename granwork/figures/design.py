"""Figures of gradient design: polish convergence and fabrication tolerance (granwork.design)."""
from __future__ import annotations

import numpy as np


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def tolerance(results: list[tuple[str, dict]]):
    """Distribution of F against sigma, one box per sigma and material; ``results``: (label,
    granwork.design.tolerance.tolerance result). The nominal MD F is the sigma = 0 point."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    sig = sorted({r["sigma"] for _, res in results for r in res["sigmas"]})
    width = 0.8 / max(len(results), 1)
    for j, (label, res) in enumerate(results):
        by = {r["sigma"]: r["F"] for r in res["sigmas"]}
        pos = [i + (j - (len(results) - 1) / 2) * width for i in range(len(sig)) if sig[i] in by]
        data = [by[s] for s in sig if s in by]
        bp = ax.boxplot(data, positions=pos, widths=width * 0.9, whis=(10, 90), showfliers=True,
                        patch_artist=True, manage_ticks=False)
        color = f"C{j}"
        for b in bp["boxes"]:
            b.set_facecolor(color)
            b.set_alpha(0.5)
        nom = res["nominal"]["md"]
        nom_text = "not MD-scored" if nom is None else f"nominal MD F {nom:.2f}"
        ax.plot([], [], color=color, lw=6, alpha=0.5, label=f"{label} ({nom_text}, {res['engine']} engine)")
    ax.set_xticks(range(len(sig)), [f"{s:g}" for s in sig])
    ax.set_xlabel("stiffness error sigma (every disk, N(0, sigma))")
    ax.set_ylabel("F (published, worst objective)")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title("Fabrication tolerance: whiskers 10-90 %", fontsize=9)
    fig.tight_layout()
    return fig


def polish_convergence(summary: dict, title: str = ""):
    """Worst gain error against linear iterations (the search: best MD-corrected and linear
    candidate after each descent) and against MD-checked rounds (refinement and grid search, linear
    and MD), from the ``granwork polish --json`` summary (its ``trace`` and ``history``)."""
    plt = _plt()
    trace, hist = summary.get("trace") or [], summary.get("history") or []
    fig, axes = plt.subplots(1, 2 if trace else 1, figsize=(9.6 if trace else 5, 3.8), squeeze=False)
    axes = axes[0]
    if trace:
        ax = axes[0]
        it = [r["iterations"] for r in trace]
        ax.plot(it, [r["candidate"] for r in trace], ".", ms=3, color="0.6", label="descent end (linear)")
        md_pts = [(r["iterations"], r["md"]) for r in trace if r["md"] is not None]
        if md_pts:
            ax.plot(*zip(*md_pts), "x", ms=4, color="C1", label="MD check")
        ax.step(it, [r["best"] for r in trace], where="post", color="C0", label="best (MD-corrected)")
        ax.set_yscale("log")
        ax.set_xlabel("linear iterations (gain + Jacobian evaluations)")
        ax.set_ylabel("worst gain error (unrounded)")
        ax.legend(fontsize=7)
        ax.set_title("search: starts and perturbed restarts", fontsize=9)
    ax = axes[-1]
    x = np.arange(len(hist))
    ax.plot(x, [r["linear"] for r in hist], "o-", ms=3, label="linear")
    ax.plot(x, [r["md"] for r in hist], "s--", ms=3, label="MD")
    for i, r in enumerate(hist):
        if r["kind"] == "grid-rounded":
            ax.axvline(i, color="0.8", lw=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("MD-checked round (refinement, then grid: rounded | passes)")
    ax.set_ylabel("worst gain error (unrounded)")
    ax.legend(fontsize=7)
    ax.set_title(title or "MD-checked rounds", fontsize=9)
    fig.tight_layout()
    return fig


def save(fig, path) -> None:
    plt = _plt()
    fig.savefig(path)
    plt.close(fig)
