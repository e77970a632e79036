"""Equal-work contours of the wall cell and the periodic cell side by side (issue 14).

Reads two campaigns' ``cwd_table.csv`` and their paths' histories (``mpfem campaign``, the same
granules packed between walls and in a periodic box), prints per level the states of every path
(T_kh, T_ke, MPa) and the free Cocks-Sinka ellipse of each cell (``fit_cocks_sinka_levels``:
semi-axes A along T_h, B along T_e, centre C, MPa), and each path's Cauchy stresses at equal
relative density, and draws both, walls left, periodic right::

    python examples/periodic_vs_walls.py WALLS_CAMPAIGN PERIODIC_CAMPAIGN [--out docs/img/periodic_vs_walls.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

#: Levels drawn (MJ/m^3): those of the thesis table that both cells reach on three paths or more.
MIN_PATHS_PER_LEVEL = 3


def _levels(folder: Path):
    """{level: [(path, T_kh, T_ke, density kg/m^3), ...]} of a campaign's table."""
    import csv

    out: dict[float, list] = {}
    with open(folder / "cwd_table.csv") as fh:
        for r in csv.DictReader(fh):
            out.setdefault(float(r["cwd_level"]), []).append(
                (r["test"], float(r["T_kh"]), float(r["T_ke"]), float(r["density"])))
    return out


#: A free ellipse per level is kept when its semi-axes stay below this multiple of the level's
#: largest stress: the radial error has its infimum at infinitely large ellipses (docs/examples.md,
#: ch7), which the free fit of a level of seven points often runs into.
MAX_SEMI_AXIS_OVER_DATA = 5.0


def _ellipses(folder: Path, cells: dict) -> dict:
    """{level: free Cocks-Sinka ellipse} of a campaign, the degenerate ones left out."""
    from mpfem.fit.cocks_sinka import fit_cocks_sinka_levels, load_cocks_sinka_data

    fits = fit_cocks_sinka_levels(load_cocks_sinka_data(folder / "cwd_table.csv"))
    out = {}
    for f in fits:
        level = float(f.level)
        top = max(max(p[1], p[2]) for p in cells.get(level, [(None, 1.0, 1.0, None)]))
        if max(f.A, f.B) <= MAX_SEMI_AXIS_OVER_DATA * top:
            out[level] = f
    return out


#: Relative densities at which the paths' states are compared too (the cells start at different
#: densities, so equal work is not equal density).
DENSITIES = (0.8, 0.9, 0.95)


def _at_density(folder: Path) -> dict:
    """{relative density: [(path, Sigma_h, Sigma_e), ...]}: each path's Cauchy stresses (MPa) where
    its relative density first reaches the value (linear between the two history rows around it).
    Cauchy, not Kirchhoff: T = J Sigma with J = rd0 / rd, and the cells start at different rd0."""
    import json

    from mpfem.io.history import read_history

    out = {rd: [] for rd in DENSITIES}
    for summary in sorted(folder.glob("*/summary.json"), key=lambda f: json.loads(f.read_text())["strain_ratio"]):
        m = read_history(summary.parent / "compact.h5")[0]["macro"]
        rho, th, te = (np.asarray(m[k]) for k in ("relative_density", "Sigma_h", "Sigma_e"))
        name = json.loads(summary.read_text())["path"]
        for rd in DENSITIES:
            k = int(np.argmax(rho >= rd - 1e-9))
            if rho[k] < rd - 1e-9:
                continue
            w = 0.0 if k == 0 else (rd - rho[k - 1]) / (rho[k] - rho[k - 1])
            lo = max(k - 1, 0)
            out[rd].append((name, float(th[lo] + w * (th[k] - th[lo])), float(te[lo] + w * (te[k] - te[lo]))))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("walls", type=Path)
    ap.add_argument("periodic", type=Path)
    ap.add_argument("--out", type=Path, default=Path("docs/img/periodic_vs_walls.png"))
    args = ap.parse_args(argv)
    cells = {"walls": _levels(args.walls), "periodic": _levels(args.periodic)}
    folders = {"walls": args.walls, "periodic": args.periodic}
    fits = {cell: _ellipses(folder, cells[cell]) for cell, folder in folders.items()}
    common = sorted(lv for lv in cells["walls"] if lv in cells["periodic"]
                    and min(len(cells["walls"][lv]), len(cells["periodic"][lv])) >= MIN_PATHS_PER_LEVEL)
    print("level MJ/m3 | cell     | path        T_kh   T_ke  (MPa) | density kg/m3")
    for lv in common:
        for cell in ("walls", "periodic"):
            for name, th, te, rho in cells[cell][lv]:
                print(f"{lv:6g}      | {cell:<8} | {name:<10} {th:6.2f} {te:6.2f}       | {rho:7.1f}")
            f = fits[cell].get(lv)
            if f is not None:
                print(f"{'':12}| {cell:<8} | ellipse A {f.A:.2f}  B {f.B:.2f}  C {f.C:.2f} MPa, "
                      f"RMS radial error {f.rms_radial_error:.1%}")
            else:
                print(f"{'':12}| {cell:<8} | free ellipse degenerate (semi-axes > {MAX_SEMI_AXIS_OVER_DATA:g} x data)")
    states = {"walls": _at_density(args.walls), "periodic": _at_density(args.periodic)}
    print("relative density | cell     | path     Sigma_h Sigma_e (MPa, Cauchy)")
    for rd in DENSITIES:
        for cell in ("walls", "periodic"):
            for name, th, te in states[cell][rd]:
                print(f"{rd:6g}           | {cell:<8} | {name:<10} {th:6.2f} {te:6.2f}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, grid = plt.subplots(2, 2, figsize=(10, 8.4), sharex="row", sharey="row")
    axes = grid[0]
    colours = plt.cm.viridis(np.linspace(0, 0.9, max(len(common), 1)))
    for ax, cell in zip(axes, ("walls", "periodic")):
        for lv, col in zip(common, colours):
            pts = cells[cell][lv]  # in the table's order: strain ratio -1/6 ... iso
            ax.plot([p[1] for p in pts], [p[2] for p in pts], "o-", color=col, ms=4, label=f"{lv:g} MJ/m³")
            f = fits[cell].get(lv)
            if f is not None:
                t = np.linspace(0, np.pi, 100)
                ax.plot(f.C + f.A * np.cos(t), f.B * np.sin(t), ":", color=col, lw=1)
        ax.set_title(f"{cell} cell")
        ax.set_xlabel("T_kh, hydrostatic Kirchhoff stress (MPa)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("T_ke, von Mises Kirchhoff stress (MPa)")
    axes[1].legend(fontsize=8)
    dcol = plt.cm.plasma(np.linspace(0, 0.8, len(DENSITIES)))
    for ax, cell in zip(grid[1], ("walls", "periodic")):
        for rd, col in zip(DENSITIES, dcol):
            pts = states[cell][rd]
            ax.plot([p[1] for p in pts], [p[2] for p in pts], "s-", color=col, ms=4, label=f"relative density {rd:g}")
        ax.set_title(f"{cell} cell: states at equal relative density")
        ax.set_xlabel("Sigma_h, hydrostatic Cauchy stress (MPa)")
        ax.grid(alpha=0.3)
    grid[1][0].set_ylabel("Sigma_e, von Mises Cauchy stress (MPa)")
    grid[1][1].legend(fontsize=8)
    fig.suptitle("The same granules between walls and in a periodic box: equal complementary work (top; "
                 "dotted: free ellipse per level)\nand equal relative density (bottom, Cauchy)", fontsize=10)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
