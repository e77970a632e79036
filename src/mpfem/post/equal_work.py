"""Tables of paths at equal complementary work, in the layout of the thesis Appendix.

The deformation-plasticity analysis (thesis ch. 7) compares loading paths at equal values of the
complementary work per unit initial volume Ω̄. :func:`equal_work_table` samples every path at a
common set of levels and returns rows with the columns of ``thesis_appendix_kirchhoff.csv``::

    cwd_level, test, cwd, density, T_ke, T_kh, sigma_e, sigma_h

``cwd_level`` and ``cwd`` in MJ/m³ (= MPa), ``density`` in **kg/m³** (the table's unit, converted
from the project's t/mm³ by the named factor :data:`KG_PER_M3_PER_T_PER_MM3`), stresses in MPa,
compressive positive.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from mpfem.errors import InputError
from mpfem.post.table import Table, read_table, write_table

#: Column order of the thesis Appendix table.
EQUAL_WORK_COLUMNS = ("cwd_level", "test", "cwd", "density", "T_ke", "T_kh", "sigma_e", "sigma_h")
#: 1 t/mm³ = 1e3 kg / 1e-9 m³ = 1e12 kg/m³.
KG_PER_M3_PER_T_PER_MM3 = 1.0e12
#: ``nearest`` accepts an end sample this close to a level outside a path's range (fraction).
NEAREST_RTOL = 0.05
#: Sampling methods of :func:`equal_work_table`.
METHODS = ("linear", "nearest")

_REQUIRED = ("complementary_work", "T_e", "T_h", "relative_density")


def _sample(measures: Mapping[str, np.ndarray], level: float, method: str, nearest_rtol: float):
    w = np.asarray(measures["complementary_work"], dtype=float)
    reached = np.nonzero(w >= level)[0]
    if method == "nearest":
        # the nearer of the two samples around the first crossing, or an end sample close enough
        k = int(reached[0]) if reached.size else w.size
        candidates = [c for c in (k - 1, k) if 0 <= c < w.size]
        i = min(candidates, key=lambda c: abs(w[c] - level))
        if (reached.size == 0 or k == 0) and abs(w[i] - level) > nearest_rtol * abs(level):
            return None
        j, t = i, 0.0
    else:
        if reached.size == 0 or level < w[0]:
            return None
        k = int(reached[0])
        if k == 0 or w[k] == level:
            i, j, t = k, k, 0.0
        else:
            i, j = k - 1, k
            t = (level - w[i]) / (w[j] - w[i])

    def value(key):
        a = np.asarray(measures[key], dtype=float)
        return float(a[i] + t * (a[j] - a[i]))

    def cauchy(key, kirchhoff):
        if key in measures:
            return value(key)
        if "J" in measures:
            return value(kirchhoff) / value("J")
        return float("nan")

    return {
        "cwd": value("complementary_work"),
        "relative_density": value("relative_density"),
        "T_ke": value("T_e"), "T_kh": value("T_h"),
        "sigma_e": cauchy("Sigma_e", "T_e"), "sigma_h": cauchy("Sigma_h", "T_h"),
    }


def equal_work_table(paths: Mapping[str, Mapping[str, np.ndarray]], levels: Sequence[float],
                     solid_density: float, method: str = "linear",
                     nearest_rtol: float = NEAREST_RTOL) -> list[dict]:
    """Sample each path at the complementary-work levels ``levels`` (MJ/m³).

    Parameters
    ----------
    paths : mapping name -> measures
        Measures of each loading path as returned by :func:`mpfem.post.macro.box_measures`
        (needed keys: ``complementary_work``, ``T_e``, ``T_h``, ``relative_density``; the Cauchy
        values come from ``Sigma_e``/``Sigma_h``, else from ``T/J``, else NaN).
    levels : sequence of float, MJ/m³
        Levels of complementary work per unit initial volume.
    solid_density : float, t/mm³
        Density of the solid material (e.g. 1.48e-9 for MCC); ``density`` in the table is
        ``relative_density * solid_density`` converted to kg/m³.
    method : "linear" or "nearest"
        ``linear`` interpolates linearly between the two samples around the first crossing of a
        level (``cwd`` equals the level); ``nearest`` takes the nearer of those two samples, as
        the thesis did with its output frames (``cwd`` is that sample's value).
    nearest_rtol : float
        With ``nearest``, a level before the first or after the last sample of a path still
        takes that end sample if it lies within this fraction of the level (a published table
        whose first row sits just above the level, for instance).

    Returns
    -------
    list of dict, keyed by :data:`EQUAL_WORK_COLUMNS`, ordered by level then by path. A path
    that never reaches a level (or starts above it) has no row for that level: nothing is
    extrapolated.
    """
    if method not in METHODS:
        raise InputError("method", f"{method!r} is not one of {METHODS}", "use 'linear' or 'nearest'")
    if not (np.isfinite(solid_density) and solid_density > 0):
        raise InputError("solid_density", f"{solid_density!r} is not a positive density",
                         "give the solid density in t/mm^3 (MCC: 1.48e-9)")
    for name, m in paths.items():
        missing = [k for k in _REQUIRED if k not in m]
        if missing:
            raise InputError(f"paths[{name!r}]", f"lacks {', '.join(missing)}",
                             "pass the dictionary returned by mpfem.post.box_measures")
    rows = []
    for level in levels:
        for name, m in paths.items():
            s = _sample(m, float(level), method, nearest_rtol)
            if s is None:
                continue
            rows.append({
                "cwd_level": float(level), "test": name, "cwd": s["cwd"],
                "density": s["relative_density"] * solid_density * KG_PER_M3_PER_T_PER_MM3,
                "T_ke": s["T_ke"], "T_kh": s["T_kh"], "sigma_e": s["sigma_e"], "sigma_h": s["sigma_h"],
            })
    return rows


def write_equal_work_table(path: str | Path, rows: Sequence[Mapping[str, object]]) -> Path:
    """Write rows of :func:`equal_work_table` as CSV in the thesis layout."""
    return write_table(path, EQUAL_WORK_COLUMNS, rows)


def paths_from_table(table: Table | str | Path, solid_density: float) -> dict[str, dict[str, np.ndarray]]:
    """Turn an equal-work table (thesis layout) back into per-path measures.

    Each ``test`` becomes a path whose samples are its rows in file order, with keys
    ``complementary_work`` (from ``cwd``), ``T_e``, ``T_h``, ``Sigma_e``, ``Sigma_h`` (MPa) and
    ``relative_density`` (``density`` in kg/m³ divided by ``solid_density`` in t/mm³). Cells that
    are not numbers become NaN. Useful for re-sampling published tables at other levels.
    """
    t = table if isinstance(table, Table) else read_table(table)
    t.require(*EQUAL_WORK_COLUMNS[1:6])
    tests = t.text("test")
    cols = {key: t.numeric(col)[0] for key, col in
            (("complementary_work", "cwd"), ("T_e", "T_ke"), ("T_h", "T_kh"), ("density", "density"))}
    for key, col in (("Sigma_e", "sigma_e"), ("Sigma_h", "sigma_h")):
        if t.has(col):
            cols[key] = t.numeric(col)[0]
    paths: dict[str, dict[str, np.ndarray]] = {}
    for name in dict.fromkeys(tests):
        idx = np.array([i for i, n in enumerate(tests) if n == name])
        m = {k: v[idx] for k, v in cols.items() if k != "density"}
        m["relative_density"] = cols["density"][idx] / (solid_density * KG_PER_M3_PER_T_PER_MM3)
        paths[name] = m
    return paths


def thesis_appendix_path() -> Path:
    """The thesis's Appendix table shipped with mpfem (``mpfem/data/thesis_appendix_kirchhoff.csv``,
    a byte-identical copy of the transcription, typos included: it is real-world data)."""
    return Path(__file__).resolve().parents[1] / "data" / "thesis_appendix_kirchhoff.csv"
