"""Contact-aware selective mass scaling on the periodic cell: the default periodic packing
(`mpfem compact --cell periodic`, 50 granules) closed die to a modest density, with and without
``contact_mass_scaling``: steps, dt, what limits it, CPU and wall time, added mass, energy
balance, penetration, overlap volume, ALLKE/ALLIE and the stress-density curve of each, and
the largest relative difference of Sigma_a (selective against geometric) at the densities of
DENSITIES that the runs reach.

    python benchmarks/bench_periodic_selective.py [--to-density 0.7] [--runs geometric,selective] [--json]

Each run is ~2-10 CPU min on one core (the default periodic packing, to rho 0.7); they run one
after the other. CPU time (``time.process_time``) is the figure to compare on a shared machine.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _common import report

#: Relative densities the curves are compared at (those above the final density are skipped).
DENSITIES = (0.6, 0.65, 0.7, 0.75, 0.8, 0.85)
#: A run to rho ends at rho less round-off (1 - 1e-16 of it): the density counts as reached.
REACHED_TOLERANCE = 1e-9
#: The curves are compared from the density at which the reference carries this fraction of its
#: final stress (below it the stress is a few per cent of the final and mostly dynamic)...
CURVE_FROM_STRESS_FRACTION = 0.05
#: ... at this many densities.
CURVE_POINTS = 60
#: Summary keys printed per run.
KEYS = ("steps", "dt", "dt_min", "increment_limited_by", "energy_balance_error", "max_ke_ie_ratio",
        "max_penetration", "overlap_volume_fraction_max", "contact_added_mass_max", "contact_mass_nodes",
        "contact_mass_energy", "relative_density_final")


def run(selective: bool, to_density: float, threads: int | None) -> dict:
    from mpfem.compaction import CompactionSpec, CompactionTest

    spec = CompactionSpec(cell="periodic", to_density=to_density, contact_mass_scaling=selective,
                          threads=threads)
    t0, c0 = time.perf_counter(), time.process_time()
    result = CompactionTest(spec).run()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    s, macro = result.summary, result.macro
    rho, sigma = np.asarray(macro["relative_density"]), np.asarray(macro["Sigma_a"])
    reached = [d for d in DENSITIES if d <= rho[-1] + REACHED_TOLERANCE]
    row = {k: s.get(k) for k in KEYS}
    row.update({"process_wall_s": wall, "process_cpu_s": cpu, "solver_wall_s": s.get("wall_s"),
                "elements": int(result.result.model.n_elements),
                "sigma_a_at": {f"{d:g}": float(np.interp(d, rho, sigma)) for d in reached}})
    return row, (rho, sigma)


def largest_difference(curve, reference) -> float:
    """Largest |Sigma_a - Sigma_a reference| at equal relative density over the densities both
    runs reach (CURVE_POINTS of them, from the first density at which the reference carries
    CURVE_FROM_STRESS_FRACTION of its final stress), over the reference's final Sigma_a."""
    (rho, sigma), (rho_ref, sigma_ref) = curve, reference
    start = rho_ref[np.argmax(sigma_ref >= CURVE_FROM_STRESS_FRACTION * sigma_ref[-1])]
    grid = np.linspace(start, min(rho[-1], rho_ref[-1]), CURVE_POINTS)
    gap = np.interp(grid, rho, sigma) - np.interp(grid, rho_ref, sigma_ref)
    return float(np.max(np.abs(gap)) / sigma_ref[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--to-density", type=float, default=0.7)
    ap.add_argument("--runs", default="geometric,selective")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows, curves = {}, {}
    for name in args.runs.split(","):
        rows[name], curves[name] = run(name == "selective", args.to_density, args.threads)
    out = {"to_density": args.to_density, "runs": rows}
    if {"geometric", "selective"} <= rows.keys():
        out["sigma_a_largest_difference_over_final"] = largest_difference(curves["selective"], curves["geometric"])
        g, s = rows["geometric"]["sigma_a_at"], rows["selective"]["sigma_a_at"]
        out["sigma_a_selective_over_geometric_minus_1"] = {d: s[d] / g[d] - 1.0 for d in g if d in s}
        out["steps_geometric_over_selective"] = rows["geometric"]["steps"] / rows["selective"]["steps"]
        out["cpu_geometric_over_selective"] = rows["geometric"]["process_cpu_s"] / rows["selective"]["process_cpu_s"]
    report("bench_periodic_selective", out, as_json=args.json)


if __name__ == "__main__":
    main()
