"""Error bars on the main job: ``mpfem study compaction``.

The result users take home from ``mpfem compact`` is the axial stress-density curve. This study
varies the run's resolution and cost knobs one at a time around the shipped defaults
(``mpfem.compaction.cell.CompactionSpec``), runs each setting to a relative density (0.9; 0.7
with ``quick``), and reads the axial Cauchy stress Sigma_a (MPa, compressive positive) at the
relative densities ``DENSITIES`` that the run reached.

Knobs and their levels (``knob_levels``), the most accurate level last:

``mesh_size``      ``"shipped"`` (the embedded packing's own meshes, 18 771 tets, mean edge
                   0.168 mm) or a size h (mm) at which the shipped particle surfaces are
                   re-meshed by gmsh (volume kept, ``mpfem.mesh.meshing.mesh_surfaces``)
``target_dt``      mass-scaling target increment (s)
``penalty_scale``  the contact penalty scale, the walls' at the mirror scale (twice it) with it
``loading_time``   loading time per unit of |ln V/V0| (s)

Error of a run at density rho against the most accurate run of its knob (finest mesh, smallest
target dt, stiffest penalty, slowest loading), the other knobs at their defaults::

    e_k(v, rho) = |Sigma_a(v, rho) / Sigma_a(ref_k, rho) - 1|,   max_rel_error = max_rho e_k(v, rho)

A setting (one value per knob) is estimated to first order by adding the knobs' errors and
multiplying their cost ratios (the one-at-a-time assumption: the knobs act independently)::

    e(s, rho) = sum_k e_k(s_k, rho),   wall_s(s) = wall_s(defaults) prod_k wall_s(s_k) / wall_s(defaults)

``recommended`` is the cheapest setting whose error is <= ``TOLERANCE`` at every density (the
all-reference setting always qualifies: its estimate is 0 by construction); ``defaults`` is the
shipped setting with the same two figures.
"""

from __future__ import annotations

import itertools
import json
import time
from pathlib import Path

import numpy as np

#: Relative densities at which the stress is read (the rows' ``sigma_a`` keys).
DENSITIES = (0.6, 0.7, 0.8, 0.9)
#: Final relative density of every run (full study) and with ``quick``.
TO_DENSITY = 0.9
QUICK_TO_DENSITY = 0.7
#: Accuracy asked of a recommended setting: relative error of Sigma_a at every density.
TOLERANCE = 0.02
#: Mesh level of the embedded packing's own meshes.
SHIPPED = "shipped"
#: Re-meshing size (mm) of the finer mesh level: 0.10 mm gives 45 k tets (2.4x the shipped
#: 18.8 k), 0.12 mm 27 k tets (1.5x), the cheaper reference of ``quick``.
FINE_MESH_SIZE = 0.10
QUICK_FINE_MESH_SIZE = 0.12
#: Levels that bracket the defaults by a factor 2 (mass scaling, loading time, penalty).
TARGET_DT_LEVELS = (4.0e-7, 2.0e-7, 1.0e-7)
#: The middle penalty level is the shipped default (compaction.cell.COMPACTION_PENALTY_SCALE).
PENALTY_LEVELS = (1.25, 2.5, 5.0)
#: Relative density within which a run's last output counts as having reached a density.
REACHED = 1.0e-6
#: Points of each run's curve kept for the plot.
CURVE_POINTS = 200


def default_setting() -> dict:
    """The shipped defaults in the study's knobs."""
    from mpfem.compaction.cell import COMPACTION_PENALTY_SCALE, DEFAULT_TARGET_DT, DEFAULT_TIME_PER_VOLUME_STRAIN

    return {"mesh_size": SHIPPED, "target_dt": DEFAULT_TARGET_DT, "penalty_scale": COMPACTION_PENALTY_SCALE,
            "loading_time": DEFAULT_TIME_PER_VOLUME_STRAIN}


def knob_levels(quick: bool = False) -> dict:
    """Each knob's levels, the most accurate last (the knob's reference run)."""
    from mpfem.compaction.cell import DEFAULT_TIME_PER_VOLUME_STRAIN

    return {"mesh_size": (SHIPPED, QUICK_FINE_MESH_SIZE if quick else FINE_MESH_SIZE),
            "target_dt": TARGET_DT_LEVELS,
            "penalty_scale": PENALTY_LEVELS,
            "loading_time": (DEFAULT_TIME_PER_VOLUME_STRAIN, 2.0 * DEFAULT_TIME_PER_VOLUME_STRAIN)}


# -- bookkeeping (pure functions of the rows) ---------------------------------------------------

def density_errors(sigma: dict, reference: dict) -> dict:
    """{rho: |sigma / reference - 1|} at the densities where both have a value."""
    return {rho: abs(sigma[rho] / reference[rho] - 1.0) for rho in sigma
            if sigma.get(rho) is not None and reference.get(rho) not in (None, 0.0)}


def tabulate(runs: dict, levels: dict, setting: dict) -> list[dict]:
    """The study's rows from ``runs`` {(knob, value): {"wall_s", "steps", "sigma_a"}} (the
    defaults' run under every knob's default value): one row per knob level, with the error
    against the knob's last (most accurate) level."""
    rows = []
    for knob, values in levels.items():
        ref = _run(runs, knob, values[-1], setting)
        for v in values:
            r = _run(runs, knob, v, setting)
            errors = density_errors(r["sigma_a"], ref["sigma_a"])
            rows.append({"knob": knob, "value": v, "wall_s": float(r["wall_s"]), "steps": int(r["steps"]),
                         "sigma_a": dict(r["sigma_a"]),
                         "max_rel_error": max(errors.values()) if errors else None})
    return rows


def _run(runs: dict, knob: str, value, setting: dict) -> dict:
    return runs[(knob, value)] if value != setting[knob] else runs[("defaults", None)]


def estimate(rows: list[dict], setting: dict, defaults: dict) -> dict:
    """First-order estimate for a setting {knob: value}: ``max_rel_error`` = max over densities
    of the sum of the knobs' errors, ``wall_s`` = the defaults' wall time times each knob's cost
    ratio to its default level."""
    by = {(r["knob"], r["value"]): r for r in rows}
    knobs = list(setting)
    wall0 = by[(knobs[0], defaults[knobs[0]])]["wall_s"]
    total: dict = {}
    wall = wall0
    for k in knobs:
        ref_value = [r["value"] for r in rows if r["knob"] == k][-1]
        for rho, e in density_errors(by[(k, setting[k])]["sigma_a"], by[(k, ref_value)]["sigma_a"]).items():
            total[rho] = total.get(rho, 0.0) + e
        wall *= by[(k, setting[k])]["wall_s"] / by[(k, defaults[k])]["wall_s"]
    return {"setting": dict(setting), "max_rel_error": max(total.values()) if total else None, "wall_s": wall}


def recommend(rows: list[dict], defaults: dict, tolerance: float = TOLERANCE) -> tuple[dict, dict]:
    """(``recommended``, ``defaults``): the cheapest setting whose estimated error is within
    ``tolerance`` at every density, and the shipped setting, each as {"setting",
    "max_rel_error", "wall_s"}."""
    levels: dict = {}
    for r in rows:
        levels.setdefault(r["knob"], []).append(r["value"])
    best = None
    for combo in itertools.product(*levels.values()):
        est = estimate(rows, dict(zip(levels, combo)), defaults)
        if est["max_rel_error"] is not None and est["max_rel_error"] <= tolerance:
            if best is None or est["wall_s"] < best["wall_s"]:
                best = est
    return best, estimate(rows, defaults, defaults)


# -- running ------------------------------------------------------------------------------------

def fine_packing(size: float):
    """The default packing with every particle re-meshed from its shipped surface at ``size``
    (mm), the tet mesh's volume restored to the surface's."""
    from mpfem.mesh.meshing import mesh_surfaces
    from mpfem.mesh.packing_io import Packing, Particle, default_packing_path, read_packing

    packing = read_packing(default_packing_path())
    meshed = mesh_surfaces([p.surface for p in packing.particles], size, remesh=True, preserve_volume=True,
                           workers=1)
    particles = [Particle.from_mesh(p.id, m.mesh) for p, m in zip(packing.particles, meshed)]
    return Packing(packing.box_min, packing.box_max, particles)


def run_setting(setting: dict, to_density: float, path: str = "closed-die", threads: int | None = None) -> dict:
    """Run one setting with ``CompactionTest`` and return {"wall_s", "steps", "sigma_a",
    "curve": (rho, Sigma_a) lists, "summary": a few summary figures}. ``wall_s`` counts building
    the model and the run, not the re-meshing."""
    from mpfem.compaction.cell import DEFAULT_TIME_PER_VOLUME_STRAIN, CompactionSpec, CompactionTest
    from mpfem.contact.walls import MIRROR_WALL_SCALE_FACTOR

    packing = None if setting["mesh_size"] == SHIPPED else fine_packing(float(setting["mesh_size"]))
    scale = float(setting["penalty_scale"])
    spec = CompactionSpec(path=path, to_density=to_density, mass_scaling={"target_dt": float(setting["target_dt"])},
                          contact_penalty_scale=scale, wall_penalty_scale=MIRROR_WALL_SCALE_FACTOR * scale,
                          threads=threads)
    t0 = time.perf_counter()
    test = CompactionTest(spec, packing=packing)
    spec.duration = test.duration * float(setting["loading_time"]) / DEFAULT_TIME_PER_VOLUME_STRAIN
    test = CompactionTest(spec, packing=test.packing)
    result = test.run()
    wall = time.perf_counter() - t0
    rho = np.asarray(result.macro["relative_density"])
    sigma = np.asarray(result.macro["Sigma_a"])
    s = result.summary
    keep = np.unique(np.linspace(0, rho.size - 1, min(CURVE_POINTS, rho.size)).astype(int))
    return {"wall_s": wall, "steps": int(s["steps"]), "sigma_a": stress_at(rho, sigma),
            "curve": [rho[keep].tolist(), sigma[keep].tolist()],
            "summary": {k: s.get(k) for k in ("elements", "dt", "added_mass_fraction", "max_ke_ie_ratio",
                                              "energy_balance_error", "max_penetration")}}


def stress_at(rho: np.ndarray, sigma: np.ndarray) -> dict:
    """{"0.6": Sigma_a, ...} interpolated at ``DENSITIES``; None where the run stopped before."""
    order = np.argsort(rho, kind="stable")
    out = {}
    for d in DENSITIES:
        out[f"{d:.1f}"] = float(np.interp(d, rho[order], sigma[order])) if rho.max() >= d - REACHED else None
    return out


def _job(args):
    key, setting, to_density, path, threads = args
    return key, run_setting(setting, to_density, path, threads)


def run_study(quick: bool = False, path: str = "closed-die", workers: int = 2, progress=None,
              to_density: float | None = None) -> dict:
    """Run the study; returns {"rows", "recommended", "defaults"} plus the runs' curves under
    ``"_curves"`` (for the plot; not printed). ``to_density`` overrides the final relative
    density (0.9, or 0.7 with ``quick``); the levels stay those of ``quick``."""
    from mpfem.compaction.path import LoadingPath

    LoadingPath.parse(path)  # a bad path is an InputError here, not in a worker
    defaults = default_setting()
    levels = knob_levels(quick)
    to_density = to_density or (QUICK_TO_DENSITY if quick else TO_DENSITY)
    jobs = [(("defaults", None), defaults)]
    for knob, values in levels.items():
        jobs += [((knob, v), {**defaults, knob: v}) for v in values if v != defaults[knob]]
    threads = 1 if workers > 1 else None
    todo = [(key, s, to_density, path, threads) for key, s in jobs]
    runs = {}
    if workers <= 1:
        for job in todo:
            key, out = _job(job)
            runs[key] = out
            if progress:
                progress(key, out)
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context(method)) as pool:
            for fut in as_completed([pool.submit(_job, j) for j in todo]):
                key, out = fut.result()
                runs[key] = out
                if progress:
                    progress(key, out)
    rows = tabulate(runs, levels, defaults)
    recommended, shipped = recommend(rows, defaults)
    return {"rows": rows, "recommended": recommended, "defaults": shipped,
            "_curves": {f"{k[0]}={k[1]}" if k[1] is not None else "defaults": r["curve"] for k, r in runs.items()},
            "_summaries": {f"{k[0]}={k[1]}" if k[1] is not None else "defaults": r["summary"]
                           for k, r in runs.items()}}


def error_band(curves: dict, levels: dict, defaults: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rho, Sigma_a of the defaults, half-width): at each density of the defaults' curve the sum
    over knobs of |Sigma_a(defaults) - Sigma_a(knob's reference)|."""
    rho, sigma = (np.asarray(c) for c in curves["defaults"])
    band = np.zeros_like(sigma)
    for knob, values in levels.items():
        if values[-1] == defaults[knob]:
            continue
        r_rho, r_sigma = (np.asarray(c) for c in curves[f"{knob}={values[-1]}"])
        inside = rho <= r_rho.max()
        ref = np.interp(rho, r_rho, r_sigma)
        band += np.where(inside, np.abs(sigma - ref), 0.0)
    return rho, sigma, band


def plot(study: dict, levels: dict, out: Path) -> Path:
    """stress-density curves of every run, the defaults' curve and its error band (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = study["_curves"]
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for name, (rho, sigma) in curves.items():
        if name != "defaults":
            ax.plot(rho, sigma, lw=0.8, label=name)
    rho, sigma, band = error_band(curves, levels, default_setting())
    ax.fill_between(rho, sigma - band, sigma + band, color="0.6", alpha=0.4, label="defaults' error band")
    ax.plot(rho, sigma, color="k", lw=1.8, label="defaults")
    ax.set_xlabel("relative density")
    ax.set_ylabel("axial Cauchy stress (MPa, compressive +)")
    ax.set_title("mpfem study compaction: one knob at a time")
    ax.legend(fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def public(study: dict) -> dict:
    """The printed keys only: rows, recommended, defaults."""
    return {k: study[k] for k in ("rows", "recommended", "defaults")}


def format_study(study: dict) -> str:
    """Plain-text table of the rows and the two settings."""
    lines = [f"{'knob':>14} {'value':>9} {'wall_s':>8} {'steps':>7} "
             + " ".join(f"{'S@' + d:>8}" for d in (f'{x:.1f}' for x in DENSITIES)) + f" {'max err':>8}"]
    for r in study["rows"]:
        sig = " ".join(f"{r['sigma_a'][d]:>8.3f}" if r["sigma_a"].get(d) is not None else f"{'-':>8}"
                       for d in (f"{x:.1f}" for x in DENSITIES))
        err = "-" if r["max_rel_error"] is None else f"{100 * r['max_rel_error']:.2f}%"
        lines.append(f"{r['knob']:>14} {r['value']!s:>9} {r['wall_s']:>8.1f} {r['steps']:>7} {sig} {err:>8}")
    for name in ("defaults", "recommended"):
        s = study[name]
        err = "-" if s["max_rel_error"] is None else f"{100 * s['max_rel_error']:.2f} %"
        lines.append(f"{name}: {json.dumps(s['setting'])}  error {err}  wall {s['wall_s']:.1f} s (estimated)")
    return "\n".join(lines)


def write(study: dict, levels: dict, folder: Path) -> dict:
    """study.json (the printed keys, the runs' summaries and curves) and study_compaction.png."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "study.json").write_text(json.dumps({**public(study), "runs": study["_summaries"],
                                                   "curves": study["_curves"]}, default=float))
    return {"json": folder / "study.json", "plot": plot(study, levels, folder / "study_compaction.png")}
