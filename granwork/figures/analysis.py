"""Figures of the analyses: one matplotlib style, the packing drawing, and one plot per analysis.

Every figure is drawn with the Agg backend inside ``style()`` and saved by ``save`` (PNG by
default, PDF or SVG on request). Colours mean the same thing everywhere: ``CASE_COLORS`` for the
four input cases, ``PORT_COLORS`` for source, inputs and output, whose disks also carry the
letters S, A, B, O in every packing drawing.
"""
from __future__ import annotations

import contextlib
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import colors as mcolors  # noqa: E402
from matplotlib import patheffects  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

from granwork.measure.score import CASES, GATES  # noqa: E402

FORMATS = ("png", "pdf", "svg")
DPI = 150
STYLE = {
    "figure.dpi": DPI, "savefig.dpi": DPI, "savefig.bbox": "tight", "savefig.pad_inches": 0.08,
    "font.size": 10, "axes.titlesize": 10.5, "axes.labelsize": 10, "legend.fontsize": 8.5,
    "xtick.labelsize": 9, "ytick.labelsize": 9, "axes.grid": True, "grid.alpha": 0.3,
    "grid.linestyle": ":", "axes.spines.top": False, "axes.spines.right": False,
    "lines.linewidth": 1.4, "legend.frameon": False, "image.cmap": "viridis",
}
CASE_COLORS = {"00": "#4c72b0", "01": "#dd8452", "10": "#55a868", "11": "#c44e52"}
PORT_COLORS = {"source": "#d62728", "input1": "#1f77b4", "input2": "#2ca02c", "output": "#9467bd"}
PORT_LETTERS = {"source": "S", "input1": "A", "input2": "B", "output": "O"}
PORT_TITLES = {"source": "source", "input1": "input 1", "input2": "input 2", "output": "output"}
STIFFNESS_CMAP = "Greys"
K_RANGE = (1.0, 10.0)


@contextlib.contextmanager
def style():
    with plt.rc_context(STYLE):
        yield


def save(fig, out_dir: Path, stem: str, fmt: str = "png") -> Path:
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS}, got {fmt!r}")
    path = Path(out_dir) / f"{stem}.{fmt}"
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, format=fmt)
    plt.close(fig)
    tmp.replace(path)
    return path


def port_map(m) -> dict[str, int]:
    return {"source": m.source_index, "input1": m.input1, "input2": m.input2, "output": m.output_index}


def _wrapped(positions: np.ndarray, lx: float) -> np.ndarray:
    p = np.array(positions, float)
    p[:, 0] = np.mod(p[:, 0], lx)
    return p


def _images(x: float, r: float, lx: float) -> list[float]:
    """x of the disk and of its periodic image when it crosses a side of the box."""
    xs = [x]
    if x < r:
        xs.append(x + lx)
    if x > lx - r:
        xs.append(x - lx)
    return xs


def draw_packing(ax, m, positions: np.ndarray, fill=None, *, cmap=None, norm=None, rim=None,
                 excluded=(), mark_ports=True, ports=None, show_index: bool = False,
                 colorbar: str | None = None, rim_label: str | None = None, legend: bool = True,
                 title: str | None = None):
    """Draw the disks of ``m`` at ``positions`` ``[n, 2]`` in the periodic box between walls.

    fill: per-disk values ``[n]`` (default: the stiffness, grey, light = soft); cmap/norm map them
        to colours. rim: a second per-disk value ``[n]`` drawn as a thick ring with the same
        colour map (the paper's two-frequency maps). excluded: disks drawn hatched grey (no value).
    mark_ports: ring and letter on the source (S), inputs (A, B) and output (O); ``ports`` picks
        which (default all four). Returns the ScalarMappable of the fill for a colour bar.
    """
    lat = m.lattice
    d = lat.diameter
    r = d / 2
    pos = _wrapped(positions, lat.lx)
    if fill is None:
        fill = m.k
        cmap = cmap or STIFFNESS_CMAP
        norm = norm or mcolors.Normalize(*K_RANGE)
        if colorbar is None:
            colorbar = "disk stiffness $k_i$"
    fill = np.asarray(fill, float)
    cmap = plt.get_cmap(cmap or "viridis")
    if norm is None:
        finite = fill[np.isfinite(fill)]
        norm = mcolors.Normalize(finite.min() if finite.size else 0, finite.max() if finite.size else 1)
    excluded = set(int(i) for i in excluded)
    clip = Rectangle((0, 0), lat.lx, lat.ly, transform=ax.transData)
    for i, (x, y) in enumerate(pos):
        for xi in _images(x, r, lat.lx):
            if i in excluded or not np.isfinite(fill[i]):
                face, hatch = "#e6e6e6", "////"
            else:
                face, hatch = cmap(norm(fill[i])), None
            inner = r * (0.62 if rim is not None else 1.0)
            if rim is not None:
                ring = (cmap(norm(rim[i])) if i not in excluded and np.isfinite(rim[i]) else "#e6e6e6")
                c = Circle((xi, y), r * 0.97, facecolor=ring, edgecolor="0.35", lw=0.5)
                c.set_clip_path(clip)
                ax.add_patch(c)
            c = Circle((xi, y), inner * (0.97 if rim is None else 1.0), facecolor=face, edgecolor="0.35",
                       lw=0.5, hatch=hatch)
            c.set_clip_path(clip)
            ax.add_patch(c)
    handles = []
    if mark_ports:
        pm = port_map(m)
        for name in (ports or pm):
            i = pm[name]
            x, y = pos[i]
            for xi in _images(x, r, lat.lx):
                c = Circle((xi, y), r * 0.97, facecolor="none", edgecolor=PORT_COLORS[name], lw=2.6)
                c.set_clip_path(clip)
                ax.add_patch(c)
            t = ax.text(x, y, PORT_LETTERS[name], ha="center", va="center", fontsize=10, fontweight="bold",
                        color="white", zorder=5)
            t.set_path_effects([patheffects.withStroke(linewidth=2.2, foreground=PORT_COLORS[name])])
            handles.append(Line2D([], [], marker="o", ls="", mfc="none", mec=PORT_COLORS[name], mew=2.2, ms=9,
                                  label=f"{PORT_LETTERS[name]}  {PORT_TITLES[name]} (#{i})"))
    if show_index:
        for i, (x, y) in enumerate(pos):
            ax.text(x + 0.32 * r, y - 0.42 * r, str(i), fontsize=5.5, color="0.25", ha="center", va="center")
    ax.plot([0, lat.lx], [0, 0], color="k", lw=3, solid_capstyle="butt")
    ax.plot([0, lat.lx], [lat.ly, lat.ly], color="k", lw=3, solid_capstyle="butt")
    for xb in (0, lat.lx):
        ax.plot([xb, xb], [0, lat.ly], color="0.5", lw=0.8, ls="--")
    ax.set_xlim(-0.02 * lat.lx, 1.02 * lat.lx)
    ax.set_ylim(-0.04 * lat.ly, 1.04 * lat.ly)
    ax.set_aspect("equal")
    ax.grid(False)
    ax.set_xticks([])
    ax.set_yticks([])
    for s in ax.spines.values():
        s.set_visible(False)
    if title:
        ax.set_title(title)
    if legend and handles:
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=2, fontsize=8,
                  handletextpad=0.3, columnspacing=1.0)
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    if colorbar:
        cb = ax.figure.colorbar(sm, ax=ax, fraction=0.04, pad=0.02)
        cb.set_label(colorbar)
    return sm


def _fmt(v: float, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if math.isinf(v):
        return "inf"
    return f"{v:.{digits}f}"


# --------------------------------------------------------------------------- response (Figs. 5, 6)

def plot_response(res, m, periods: float = 4.0):
    """Packing, gains against the NAND table, and per case the last ``periods`` periods of the
    signals and their spectra."""
    with style():
        fig = plt.figure(figsize=(15, 11.5))
        gs = fig.add_gridspec(4, 3, width_ratios=[1.25, 1.2, 1.2], hspace=0.5, wspace=0.4)
        ax_p = fig.add_subplot(gs[0:2, 0])
        draw_packing(ax_p, m, res.relaxed, title="packing (relaxed)", show_index=True)
        ax_g = fig.add_subplot(gs[2:4, 0])
        _gain_bars(ax_g, res.gains)
        w = res.omega
        n_show = int(round(periods * 2 * math.pi / (w * res.dt)))
        sl = slice(len(res.t) - min(n_show, len(res.t) - res.start), len(res.t))
        target = dict(zip(CASES, GATES["nand"]))
        names = ("source", "input1", "input2", "output")
        styles = {"source": "-", "input1": "--", "input2": ":", "output": "-"}
        for row, c in enumerate(CASES):
            ax_t = fig.add_subplot(gs[row, 1])
            ax_s = fig.add_subplot(gs[row, 2])
            sig = res.signals[c]
            for k, name in enumerate(names):
                lw = 2.0 if name == "output" else 1.2
                ax_t.plot(res.t[sl], sig[k, sl] * 1e3, styles[name], color=PORT_COLORS[name], lw=lw,
                          label=PORT_TITLES[name])
                ax_s.semilogy(res.freq, np.maximum(res.spectra[c][k], 1e-12), styles[name],
                              color=PORT_COLORS[name], lw=lw, label=PORT_TITLES[name])
            g = res.gains[CASES.index(c)]
            ax_t.set_title(f"case {c} (A={c[0]}, B={c[1]}):  G$_{{{c}}}$ = {g:.3f},  NAND target {target[c]}",
                           loc="left", color=CASE_COLORS[c], fontweight="bold")
            ax_t.set_ylabel("x - x$_{relaxed}$ (10$^{-3}$)")
            ax_s.axvline(w, color="0.3", lw=0.8, ls="--")
            hi = max(4 * w, 60.0)
            ax_s.set_xlim(0, min(hi, res.freq[-1]))
            band = res.spectra[c][:, res.freq <= hi]
            top = np.nanmax(band) if band.size else 1e-3
            ax_s.set_ylim(top * 1e-5, top * 3)
            out_at = np.interp(w, res.freq, res.spectra[c][3])
            ax_s.annotate(f"output at $\\omega$={w:g}: {out_at:.2e}", xy=(w, out_at), xytext=(0.55, 0.86),
                          textcoords="axes fraction", fontsize=8, arrowprops=dict(arrowstyle="->", lw=0.7))
            ax_s.set_ylabel("|X($\\omega$)| / n")
            if row == 0:
                handles, labels = ax_t.get_legend_handles_labels()
                fig.legend(handles, labels, loc="upper center", ncol=4, bbox_to_anchor=(0.62, 0.965), fontsize=9)
                fig.text(0.47, 0.935, f"signals, last {periods:g} periods", ha="center", fontsize=10.5)
                fig.text(0.78, 0.935, "spectra of the recorded window (second half)", ha="center", fontsize=10.5)
            if row == 3:
                ax_t.set_xlabel("time t")
                ax_s.set_xlabel("angular frequency $\\omega$ (rad per time unit)")
        fig.suptitle(f"Response of {m.name or 'the material'} at $\\omega$ = {w:g} ({res.engine}):  "
                     f"F = {_fmt(res.fitness, 2)},  NAND-ness M = {_fmt(res.nandness, 2)}", fontsize=12, y=0.995)
        return fig


def _gain_bars(ax, gains):
    x = np.arange(4)
    ax.bar(x, gains, color=[CASE_COLORS[c] for c in CASES], width=0.6, label="gain")
    ax.scatter(x, GATES["nand"], marker="_", s=900, color="k", lw=2.2, zorder=4, label="NAND truth table")
    for xi, g in zip(x, gains):
        ax.text(xi, g + 0.03, f"{g:.3f}", ha="center", va="bottom", fontsize=9)
    ax.set_xticks(x, [f"{c[0]}{c[1]}" for c in CASES])
    ax.set_xlabel("input case (A B)")
    ax.set_ylabel("gain G = out / (src + in1 + in2)")
    ax.set_ylim(0, max(1.35, float(np.nanmax(gains)) * 1.2))
    ax.legend(loc="upper right")
    ax.set_title("gains against the NAND truth table")


# --------------------------------------------------------------------------- sweep (Fig. 7)

def plot_sweep(sw, m, peak_idx, design_omega=None):
    with style():
        fig, (ax_g, ax_m) = plt.subplots(2, 1, figsize=(9, 7.5), sharex=True, gridspec_kw=dict(hspace=0.12))
        w = sw.omegas
        for j, c in enumerate(CASES):
            ax_g.plot(w, sw.gains[:, j], "-o", ms=2.5, color=CASE_COLORS[c], label=f"G$_{{{c}}}$")
        ax_g.axhline(1, color="0.4", lw=0.8, ls="--")
        ax_g.axhline(0, color="0.4", lw=0.8, ls="--")
        ax_g.set_ylabel("gain")
        ax_g.legend(ncol=4, loc="upper right")
        ax_g.set_title(f"Frequency sweep of {m.name or 'the material'}: gains (top) and NAND-ness (bottom)")
        M = np.array(sw.nandness, float)
        finite = np.isfinite(M) & (M > 0)
        ax_m.semilogy(w[finite], M[finite], "-o", ms=3, color="k", label="NAND-ness M = G00 G01 G10 / G11")
        top = (M[finite].max() if finite.any() else 1.0) * 3
        inf = np.isposinf(M)
        if inf.any():
            ax_m.scatter(w[inf], np.full(inf.sum(), top), marker="^", color="0.5", s=30,
                         label="M infinite (G11 rounds to 0)", clip_on=False)
        strongest = sorted((i for i in peak_idx if finite[i]), key=lambda i: -M[i])[:6]
        for i in peak_idx:
            if finite[i] and i in strongest:
                ax_m.scatter([w[i]], [M[i]], s=90, facecolor="none", edgecolor="#c44e52", lw=1.8, zorder=5)
                ax_m.annotate(f"$\\omega$={w[i]:g}\nM={M[i]:.2g}", (w[i], M[i]), xytext=(0, 9),
                              textcoords="offset points", ha="center", fontsize=7.5, color="#c44e52")
        if peak_idx.size:
            ax_m.scatter([], [], s=90, facecolor="none", edgecolor="#c44e52", lw=1.8, label="peaks")
        ax_m.axhline(1, color="0.4", lw=0.8, ls="--")
        if design_omega is not None:
            for ax in (ax_g, ax_m):
                ax.axvline(design_omega, color="#8172b2", lw=1.0, ls="-.")
            ax_g.text(design_omega, ax_g.get_ylim()[1], f" design $\\omega$={design_omega:g}", color="#8172b2",
                      va="top", fontsize=8)
        ax_m.set_ylim(top=top * 4)
        ax_m.set_xlabel("drive angular frequency $\\omega$ (rad per time unit)")
        ax_m.set_ylabel("NAND-ness M (log)")
        ax_m.legend(loc="lower left", fontsize=8)
        return fig


# --------------------------------------------------------------------------- map (Figs. 8, 12)

def _full(n, particles, values):
    out = np.full(n, np.nan)
    out[particles] = values
    return out


def plot_map(pm, m):
    """F, M and the four gains of every candidate output drawn on the packing (rim: second omega)."""
    ws = pm.omegas
    two = len(ws) == 2
    n = m.n
    ex = [m.source_index, m.input1, m.input2]
    rim_label = (f"$\\omega$={ws[0]:g}", f"$\\omega$={ws[1]:g}") if two else None
    with style():
        fig, axes = plt.subplots(2, 4, figsize=(20, 8.4), gridspec_kw=dict(hspace=0.3, wspace=0.22))
        fvals = [pm.fitness[w] for w in ws]
        fmax = max(float(np.nanmax(v)) for v in fvals)
        F = [_full(n, pm.particles, v) for v in fvals]
        draw_packing(axes[0, 0], m, pm.relaxed, F[0], cmap="viridis_r", norm=mcolors.Normalize(0, max(fmax, 0.5)),
                     rim=F[1] if two else None, excluded=ex, colorbar="fitness F (lower is better)",
                     rim_label=rim_label, title="fitness F of each particle as the output", legend=False)
        Mv = [np.where(np.isposinf(pm.nandness[w]), np.nan, pm.nandness[w]) for w in ws]
        pos = np.concatenate([v[np.isfinite(v) & (v > 0)] for v in Mv])
        lo, hi = (pos.min(), pos.max()) if pos.size else (0.1, 10)
        lo = min(lo, hi / 10)
        Mf = [_full(n, pm.particles, np.where(v > 0, v, np.nan)) for v in Mv]
        draw_packing(axes[0, 1], m, pm.relaxed, Mf[0], cmap="magma", norm=mcolors.LogNorm(lo, hi),
                     rim=Mf[1] if two else None, excluded=ex, colorbar="NAND-ness M (log)", rim_label=rim_label,
                     title="NAND-ness M of each particle as the output", legend=False)
        ax = axes[0, 2]
        draw_packing(ax, m, pm.relaxed, show_index=True, title="packing, ports and particle numbers")
        gmax = max(float(np.nanmax(pm.gains[w])) for w in ws)
        gnorm = mcolors.Normalize(0, max(gmax, 1.0))
        for j, c in enumerate(CASES):
            G = [_full(n, pm.particles, pm.gains[w][:, j]) for w in ws]
            draw_packing(axes[1, j], m, pm.relaxed, G[0], cmap="cividis", norm=gnorm, rim=G[1] if two else None,
                         excluded=ex, colorbar=f"gain G$_{{{c}}}$", rim_label=rim_label,
                         title=f"gain G$_{{{c}}}$ (NAND target {GATES['nand'][j]})", legend=False)
        lines = []
        for w in ws:
            b = pm.best(w)
            k = int(np.flatnonzero(pm.particles == b)[0])
            g = pm.gains[w][k]
            lines.append(f"omega = {w:g}:\n  best output #{b}: F = {pm.fitness[w][k]:.2f}\n"
                         f"  G = ({g[0]:.2f}, {g[1]:.2f}, {g[2]:.2f}, {g[3]:.2f})")
            cur = int(np.flatnonzero(pm.particles == m.output_index)[0]) if m.output_index in pm.particles else None
            if cur is not None:
                lines.append(f"  material's output #{m.output_index}: F = {pm.fitness[w][cur]:.2f}\n")
        axes[0, 3].axis("off")
        axes[0, 3].text(0.0, 0.5, "\n".join(lines), ha="left", va="center", fontsize=9, family="monospace",
                        transform=axes[0, 3].transAxes, wrap=True)
        what = (f"fill $\\omega$={ws[0]:g}, rim $\\omega$={ws[1]:g}" if two else f"$\\omega$={ws[0]:g}")
        fig.suptitle(f"Every particle as the output ({what}); source and inputs hatched", fontsize=12)
        return fig


# --------------------------------------------------------------------------- modes

def plot_modes(spectra, m, drive_omegas=()):
    """Mode frequencies against index (every source given), the largest gap shaded."""
    with style():
        fig, (ax, ax_h) = plt.subplots(1, 2, figsize=(10, 5.2), sharey=True,
                                       gridspec_kw=dict(width_ratios=[3, 1], wspace=0.05))
        marks = {"analytic": dict(marker="o", mfc="none", ms=6, color="#4c72b0"),
                 "lammps": dict(marker="x", ms=5, color="#c44e52")}
        for s in spectra:
            ax.plot(np.arange(len(s.omegas)), s.omegas, ls="", label=f"{s.source} ({len(s.omegas)} modes)",
                    **marks.get(s.source, {}))
        s0 = spectra[0]
        lo, hi, i = s0.gap
        ax.axhspan(lo, hi, color="#dd8452", alpha=0.25, lw=0)
        ax.text(0.03, (lo + hi) / 2, f"largest gap: $\\omega_{{low}}$={lo:.2f}, $\\omega_{{high}}$={hi:.2f}, "
                f"$\\Delta\\omega$={hi - lo:.2f}", va="center", fontsize=9, transform=ax.get_yaxis_transform())
        for w in drive_omegas:
            ax.axhline(w, color="#8172b2", lw=1, ls="-.")
            ax.text(len(s0.omegas) * 0.99, w, f"drive $\\omega$={w:g}", color="#8172b2", ha="right", va="bottom",
                    fontsize=8)
        ax.set_xlabel("mode index k")
        ax.set_ylabel("mode angular frequency $\\omega_k$")
        held = f", ports {list(s0.held)} held" if s0.held else ", all disks free"
        ax.set_title(f"Normal modes of the relaxed packing ({2 * m.n - 2 * len(s0.held)} DOFs{held})")
        ax.legend(loc="upper left")
        ax_h.hist(s0.omegas, bins=30, orientation="horizontal", color="0.6")
        ax_h.axhspan(lo, hi, color="#dd8452", alpha=0.25, lw=0)
        ax_h.set_xlabel("modes per bin")
        ax_h.set_title("density of states")
        return fig


# --------------------------------------------------------------------------- robustness (Fig. 13)

def plot_robustness(rob, m):
    rows = rob.summary()
    s = rob.snrs
    with style():
        fig, (ax_g, ax_m) = plt.subplots(2, 1, figsize=(9, 7.5), sharex=True, gridspec_kw=dict(hspace=0.12))
        for j, c in enumerate(CASES):
            mean = np.array([r["gains_mean"][c] if r["gains_mean"][c] is not None else np.nan for r in rows])
            std = np.array([r["gains_std"][c] if r["gains_std"][c] is not None else np.nan for r in rows])
            ax_g.plot(s, mean, "-o", ms=3, color=CASE_COLORS[c], label=f"G$_{{{c}}}$ mean $\\pm$ std")
            ax_g.fill_between(s, mean - std, mean + std, color=CASE_COLORS[c], alpha=0.2, lw=0)
            if rob.noiseless is not None:
                ax_g.axhline(rob.noiseless[j], color=CASE_COLORS[c], lw=0.8, ls="--")
        ax_g.plot([], [], color="0.4", ls="--", lw=0.8, label="without noise")
        ax_g.set_ylabel("gain")
        ax_g.legend(ncol=3, fontsize=8, loc="best")
        noisy = "inputs and source" if rob.noisy_source else "inputs carrying a 1"
        ax_g.set_title(f"Robustness at $\\omega$={rob.omega:g}: white Gaussian noise on the {noisy}, "
                       f"{rob.gains.shape[1]} trials per SNR (seed {rob.seed})")
        M = np.array([r["nandness_mean"] if r["nandness_mean"] is not None else np.nan for r in rows])
        Ms = np.array([r["nandness_std"] if r["nandness_std"] is not None else np.nan for r in rows])
        ok = np.isfinite(M) & (M > 0)
        ax_m.errorbar(s[ok], M[ok], yerr=Ms[ok], fmt="-o", ms=3, color="k", capsize=2, label="NAND-ness mean $\\pm$ std")
        ax_m.set_yscale("log")
        if rob.noiseless is not None:
            from granwork.measure.score import nandness
            m0 = nandness(rob.noiseless)
            if np.isfinite(m0) and m0 > 0:
                ax_m.axhline(m0, color="0.4", ls="--", lw=0.8, label=f"without noise (M={m0:.2f})")
        failed = np.array([r["failed"] for r in rows])
        pad = (s.max() - s.min()) * 0.04 if s.size > 1 else 1.0
        for ax in (ax_g, ax_m):
            ax.set_xlim(s.min() - pad, s.max() + pad)
            for x, f in zip(s, failed):
                if f:
                    ax.axvline(x, color="#c44e52", lw=0.8, ls=":")
        for x, f in zip(s, failed):
            if f:
                ax_m.text(x, 0.5, f"{f}/{rob.gains.shape[1]} trials failed (packing blew up)", rotation=90,
                          transform=ax_m.get_xaxis_transform(), ha="right", va="center", fontsize=7.5,
                          color="#c44e52")
        ax_m.axhline(1, color="0.6", lw=0.6)
        snr_def = ("SNR = 10 log$_{10}$(P$_{signal}$/$\\sigma^2$), P$_{signal}$ = A$^2$/2"
                   if rob.definition == "standard" else
                   "published SNR: P$_{signal}$ = mean of A sin($\\omega$t) (not a power)")
        ax_m.set_xlabel(f"{snr_def}  (dB)")
        ax_m.set_ylabel("NAND-ness M (log)")
        ax_m.legend(loc="best", fontsize=8)
        return fig
