"""The cost of one history row of the compaction recorder (``ParticleRecorder.record``) at scale:
the element path of session 7 (the (m, 6) element stresses, then ``particle_measures``) against
the state path of session 8 (``state_particle_measures``: the J2 state summed per particle).

    python benchmarks/bench_rows.py [--particles 1000] [--steps 300] [--rounds 5] [--json]

Builds the closed-die compaction of the ``--particles`` packing (``mpfem packing --n N --seed 1``,
cached under benchmarks/results/packings/ by ``mpfem.perf.scale.packing_path``; 27 is the
embedded default), runs it ``--steps`` steps on one thread (the particles touch and yield), then
times on its last state, ``--rounds`` times each, interleaved, CPU seconds (process time: the
figure a shared machine's load does not inflate on one thread), the fastest and the median:

- ``row_old``: what a row computed before session 8 (element stresses, particle measures, pairs,
  contact measures, surface areas, cell volume);
- ``row_new``: ``ParticleRecorder.record`` as shipped;
- its pieces: ``stress_old`` (element_stresses + particle_measures), ``stress_new``
  (state_particle_measures), ``pairs`` (particle_pairs + contact_measures), ``surface_areas``,
  and the compaction's other row observer, ``AffineKinetic.record`` (compaction.quasi_static;
  ``affine_kinetic_old``: its session-7 form, the (n, 3) affine field and numpy sums, whose
  ``mass @`` runs on OpenBLAS's threads unless OPENBLAS_NUM_THREADS=1);
- ``step``: CPU seconds per step of the run (between its first and last history rows, rows
  included), and each row's share of the HISTORY_EVERY steps between rows.

It also prints how far the two paths' particle stresses differ (relative to the largest particle
stress): round-off.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numba
import numpy as np
from _common import report


def build_and_run(particles: int, steps: int):
    """(test, result, CPU s per step) of ``steps`` steps of the closed die of ``particles``."""
    from mpfem.compaction import CompactionSpec, CompactionTest
    from mpfem.perf.scale import TO_DENSITY, packing_path

    path, _ = packing_path(particles)
    test = CompactionTest(CompactionSpec(packing=path, to_density=TO_DENSITY, threads=1))
    build = test.simulation

    def simulation():
        sim = build()
        sim.max_steps = steps
        return sim

    stamps = []
    test.simulation = simulation
    test.progress = lambda t, state, energies: stamps.append((state.step, time.process_time()))
    result = test.run()
    (s0, c0), (s1, c1) = stamps[0], stamps[-1]
    return test, result, (c1 - c0) / max(s1 - s0, 1)


def old_row(recorder, state):
    """The row of session 7's ``ParticleRecorder.record`` (its computations, not its appends)."""
    from mpfem.compaction.particles import current_volumes, element_stresses
    from mpfem.post.particles import contact_measures, particle_measures, surface_areas

    model, P = recorder.model, recorder.n_parts
    volume = current_volumes(model, state)
    stress, eqps = element_stresses(model, state)
    pm = particle_measures(state.x, model.geometry.tets, model.topology.elem_part, P, stress, eqps, volume)
    pairs = recorder.pairs(state)
    cm = contact_measures(pairs["part_a"], pairs["part_b"], pairs["normal_force"], pairs["area"], P)
    surface_areas(state.x, model.surface_triangles, model.surface_part, P)
    float(np.prod(recorder.test.edge_lengths(state)))
    return pm, cm


def pieces(test, state) -> dict:
    """name -> a call of no arguments (the timed pieces of the module docstring)."""
    from mpfem.compaction.particles import current_volumes, element_stresses, state_particle_measures
    from mpfem.post.particles import contact_measures, particle_measures, surface_areas

    rec = test.recorder
    model, P = rec.model, rec.n_parts

    def stress_old():
        stress, eqps = element_stresses(model, state)
        return particle_measures(state.x, model.geometry.tets, model.topology.elem_part, P, stress, eqps,
                                 current_volumes(model, state))

    def pairs():
        p = rec.pairs(state)
        return contact_measures(p["part_a"], p["part_b"], p["normal_force"], p["area"], P)

    out = {"row_old": lambda: old_row(rec, state), "row_new": lambda: rec.record(state),
           "stress_old": stress_old, "stress_new": lambda: state_particle_measures(model, state),
           "pairs": pairs, "surface_areas": lambda: surface_areas(state.x, model.surface_triangles, model.surface_part, P)}
    if getattr(test, "kinetic", None) is not None:
        from mpfem.compaction.quasi_static import affine_velocity

        def affine_kinetic_old():  # session 7's AffineKinetic.record: the (n, 3) field, then numpy
            v_aff, _ = affine_velocity(test.kinetic.walls, state)
            dv = state.v - v_aff
            mass = test.kinetic.mass
            return (0.5 * float(mass @ np.einsum("ij,ij->i", v_aff, v_aff)),
                    0.5 * float(mass @ np.einsum("ij,ij->i", dv, dv)))

        out["affine_kinetic_old"] = affine_kinetic_old
        out["affine_kinetic"] = lambda: test.kinetic.record(state)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--particles", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    numba.set_num_threads(1)
    from mpfem.compaction.particles import state_particle_measures

    t0 = time.process_time()
    test, result, step_s = build_and_run(args.particles, args.steps)
    run_cpu = time.process_time() - t0
    model, state = result.result.model, result.result.state
    calls = pieces(test, state)
    for fn in calls.values():  # compiled and warm
        fn()
    times = {k: [] for k in calls}
    for _ in range(args.rounds):
        for k, fn in calls.items():
            c0 = time.process_time()
            fn()
            times[k].append(time.process_time() - c0)
    new = state_particle_measures(model, state)
    old, _ = old_row(test.recorder, state)
    every = test.spec.history_every
    data = {"particles": len(model.parts), "tets": model.n_elements, "nodes": model.n_nodes, "steps_run": args.steps,
            "run_cpu_s": run_cpu, "rounds": args.rounds, "threads": 1, "history_every": every,
            "eqps_max": float(new["equivalent_plastic_strain"].max()),
            "step_cpu_s": step_s,
            "cpu_s_fastest": {k: min(v) for k, v in times.items()},
            "cpu_s_median": {k: statistics.median(v) for k, v in times.items()},
            "row_share_of_loop_old": min(times["row_old"]) / (every * step_s),
            "row_share_of_loop_new": min(times["row_new"]) / (every * step_s),
            "row_speedup": min(times["row_old"]) / min(times["row_new"]),
            "rows_with_affine_kinetic_cpu_s": {
                "old": min(times["row_old"]) + min(times.get("affine_kinetic_old", [0.0])),
                "new": min(times["row_new"]) + min(times.get("affine_kinetic", [0.0]))},
            "stress_max_rel_difference": float(np.abs(new["stress"] - old["stress"]).max()
                                               / np.abs(old["stress"]).max()),
            "volume_centroid_eqps_same_bits": all(new[k].tobytes() == old[k].tobytes()
                                                  for k in ("volume", "centroid", "equivalent_plastic_strain"))}
    report(f"bench_rows_{len(model.parts)}", data, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
