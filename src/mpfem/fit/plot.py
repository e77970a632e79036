"""Figures of the Cocks–Sinka analysis (matplotlib, PNG, Agg canvas; pyplot is not used).

:func:`plot_contours` draws contours of constant Ω̄ in Kirchhoff (T_h, T_e) space with the data
points (as thesis Fig. 7-3); :func:`plot_functions` draws A, B, C against Ω̄ with the per-level
free-ellipse values (Fig. 7-4); :func:`plot_cocks_sinka` puts both side by side in one PNG.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: Figure size (inches) of one panel and the resolution of the PNGs.
PANEL_SIZE_IN = (6.0, 4.8)
DPI = 120
#: Margin around the data in the contour plot, as a fraction of the largest stress.
PLOT_MARGIN = 0.05
#: Points along each contour.
CONTOUR_POINTS = 181


def plot_contours(ax, params, data=None, levels=None):
    """Contours ψ = 0 of ``params`` at ``levels`` (default: the data's levels) and the data points.

    Axes: T_h (MPa) horizontal, T_e (MPa) vertical, compressive positive.
    """
    if levels is None:
        levels = data.levels if data is not None else np.linspace(5.0, 70.0, 6)
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    colours = cmap(np.linspace(0.0, 0.9, len(levels)))
    for lv, colour in zip(levels, colours):
        w = float(np.mean(data.cwd[data.level == lv])) if data is not None and np.any(data.level == lv) else float(lv)
        th, te = params.contour(w, CONTOUR_POINTS)
        ax.plot(th, te, color=colour, lw=1.2, label=f"{lv:g}")
    if data is not None:
        markers = "osD^v<>ph*"
        for k, name in enumerate(data.paths):
            m = data.path == name
            ax.plot(data.T_h[m], data.T_e[m], ls="none", marker=markers[k % len(markers)], ms=4,
                    mfc="none", color="k", label=name)
    ax.set_xlabel("Kirchhoff hydrostatic stress $T_h$ (MPa)")
    ax.set_ylabel("Kirchhoff effective stress $T_e$ (MPa)")
    if data is not None:  # frame the data, so a poor parameter set shows as contours leaving it
        span = max(np.max(data.T_h), np.max(data.T_e))
        ax.set_xlim(min(0.0, np.min(data.T_h)) - PLOT_MARGIN * span, np.max(data.T_h) + 3 * PLOT_MARGIN * span)
        ax.set_ylim(0.0, np.max(data.T_e) + 3 * PLOT_MARGIN * span)
    else:
        ax.set_ylim(bottom=0.0)
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper left", fontsize=6, ncol=2, title="$\\bar\\Omega$ (MJ/m³) / path", title_fontsize=6)
    ax.set_title("Contours of constant complementary work")


def plot_functions(ax, params, level_fits=(), cwd_max=None):
    """A(Ω̄), B(Ω̄), C(Ω̄) of ``params`` (lines) and free per-level values (markers)."""
    wmax = cwd_max or (max(f.cwd for f in level_fits) * 1.1 if level_fits else 80.0)
    w = np.linspace(0.0, wmax, 200)
    for name, fn, marker in (("A", params.A, "o"), ("B", params.B, "s"), ("C", params.C, "^")):
        line, = ax.plot(w, fn(w), label=f"{name}($\\bar\\Omega$)")
        if level_fits:
            ax.plot([f.cwd for f in level_fits], [getattr(f, name) for f in level_fits], ls="none",
                    marker=marker, mfc="none", color=line.get_color())
    ax.set_xlabel("complementary work per unit initial volume $\\bar\\Omega$ (MJ/m³)")
    ax.set_ylabel("A, B, C (MPa)")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7)
    ax.set_title("Ellipse functions (markers: free fit per level)")


def plot_cocks_sinka(path, params, data=None, level_fits=()) -> Path:
    """Write a two-panel PNG: contours with data (Fig. 7-3) and A, B, C against Ω̄ (Fig. 7-4)."""
    from matplotlib.figure import Figure  # no pyplot: no global state, renders with Agg

    fig = Figure(figsize=(2 * PANEL_SIZE_IN[0], PANEL_SIZE_IN[1]))
    axes = fig.subplots(1, 2)
    plot_contours(axes[0], params, data)
    plot_functions(axes[1], params, level_fits)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=DPI)
    return out
