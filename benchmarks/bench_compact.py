"""Wall time of the main job: `mpfem compact` on the default packing (closed die to 0.85).

Prints steps, steps per second, ns per element-step of the whole step (elements, contact,
walls, bookkeeping), wall time, and the accuracy figures of the run; writes
results/bench_compact.json. ``--mesh-size H`` remeshes the default packing's shipped surfaces
at H mm first (e.g. 0.07 gives a thesis-sized model of ~110 k tets) to time that size.

    python benchmarks/bench_compact.py [--to-density 0.85] [--mesh-size H] [--threads N] [--json]
"""

from __future__ import annotations

import argparse
import time

from _common import report


def remeshed_default_packing(size: float):
    """The default packing with its particles remeshed from their shipped surfaces at ``size``."""
    from mpfem.mesh.meshing import mesh_surfaces
    from mpfem.mesh.packing_io import Packing, Particle, default_packing_path, read_packing

    packing = read_packing(default_packing_path())
    surfaces = [p.surface for p in packing.particles]
    meshed = mesh_surfaces(surfaces, size, remesh=True)
    particles = [Particle.from_mesh(p.id, m.mesh) for p, m in zip(packing.particles, meshed)]
    return Packing(packing.box_min, packing.box_max, particles)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--to-density", type=float, default=0.85)
    ap.add_argument("--mesh-size", type=float, help="remesh the default packing at this size (mm)")
    ap.add_argument("--threads", type=int)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from mpfem.compaction import CompactionSpec, CompactionTest

    packing = remeshed_default_packing(args.mesh_size) if args.mesh_size else None
    spec = CompactionSpec(to_density=args.to_density, threads=args.threads)
    t0 = time.perf_counter()
    result = CompactionTest(spec, packing=packing).run()
    wall = time.perf_counter() - t0
    s = result.summary
    report("bench_compact", {
        "elements": s["elements"], "nodes": s["nodes"], "particles": s["particles"], "steps": s["steps"],
        "dt": s["dt"], "increment_limited_by": s["increment_limited_by"],
        "wall_s_total": wall, "wall_s_steps": s["wall_s"], "steps_per_second": s["steps"] / s["wall_s"],
        "ns_per_element_step_whole_step": s["wall_s"] / (s["steps"] * s["elements"]) * 1e9,
        "relative_density_final": s["relative_density_final"], "axial_stress_final_MPa": s["axial_stress_final"],
        "energy_balance_error": s["energy_balance_error"], "max_ke_ie_ratio": s["max_ke_ie_ratio"],
        "added_mass_fraction": s["added_mass_fraction"],
        "target_thesis_size_15_min": "see wall_s_total with --mesh-size 0.07",
    }, as_json=args.json)


if __name__ == "__main__":
    main()
