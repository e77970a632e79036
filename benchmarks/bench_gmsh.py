"""J2 tet4-anp element kernel on a gmsh cube, as meshed (gmsh's numbering), renumbered by
mpfem (reverse Cuthill-McKee per part, build_model's default) and in a space-filling-curve
(Morton) order, beside the structured box as numbered and renumbered: ns per element-step on
1 and 2 threads.

    python benchmarks/bench_gmsh.py [--tets 120000] [--steps 40] [--threads 1,2] [--meshes a,b] [--json]

Kernel: ``perf.elements.element_benchmark`` (the bare element step from a warmed-up state,
``--steps`` steps x ``REPEATS``, median).

The whole step does the same element work: the same model (``build_mesh_model``: the affine,
isochoric initial velocity field that makes the J2 elements yield) and the same
``WARMUP_STEPS`` before the timed ``--steps`` steps (at the solver's own increment), in a ``Simulation`` with its
history rows, increment estimator and two fixed walls on the faces the body stretches
into (z), on each thread count. Inside the same run the element forces
(``InternalForce.apply``) are timed too, so every row says what the step costs beyond the
element kernel (``*_all_in_over_element``, the issue-15 target <= 1.5) on exactly that run's
material state. Both figures report the plastic fraction of the elements at the end.

(Before 2026-12-15 the whole step pressed a top wall 1 % over 1e-4 s: its 200 steps moved the
wall 2e-4 of the height and stayed elastic, while the kernel's elements were 99.5 % plastic;
and the kernel's 10-step blocks each paid a Lanczos increment estimate (``perf.elements``). So
the "whole step" read less than the kernel alone: 124 against 168 ns on an idle machine.
docs/performance.md, "Kernel and whole step measured on the same work".)

The Morton order is made here, not by mpfem: nodes sorted by the bit-interleaved code of
their coordinates quantised to ``MORTON_BITS`` bits per axis, elements then sorted by their
two smallest new node indices (the rule of ``solver.model.locality_order``); the model is then
built with ``renumber=False`` so that mpfem keeps that order.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

#: Bits per axis of the Morton code (3 x 21 = 63 bits fit a uint64).
MORTON_BITS = 21
#: Steps before the timing starts (the element benchmark's warm-up: the elements have yielded).
WARMUP_STEPS = 40
#: Timed blocks of the kernel benchmark (median).
REPEATS = 5
#: A timed block of 10 steps right after the state copy reads ~15 % above one of 40 (the first
#: steps refill the caches), so the default block is 40 steps.
DEFAULT_STEPS = 40
#: The mesh variants, in the order they run.
MESHES = ("box_as_numbered", "box_renumbered", "gmsh_as_meshed", "gmsh_renumbered", "gmsh_morton")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tets", type=int, default=120_000)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="timed steps per block")
    ap.add_argument("--meshes", default=",".join(MESHES), help="comma-separated subset of " + ", ".join(MESHES))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from mpfem.mesh.primitives import box
    from mpfem.perf.elements import BOX_EDGE, box_divisions, build_mesh_model, element_benchmark, gmsh_cube

    t0 = time.perf_counter()
    mesh = gmsh_cube(args.tets)
    mesh_s = time.perf_counter() - t0
    nx, ny, nz = box_divisions(mesh.n_tets)
    box_mesh = box((BOX_EDGE, BOX_EDGE, BOX_EDGE / nx * nz), (nx, ny, nz))
    # (mesh, renumber by build_model): the variants, each built as build_model would
    meshes = {"box_as_numbered": (box_mesh, False), "box_renumbered": (box_mesh, True),
              "gmsh_as_meshed": (mesh, False), "gmsh_renumbered": (mesh, True),
              "gmsh_morton": (morton_ordered(mesh), False)}
    rows = {"gmsh_tets": mesh.n_tets, "box_tets": box_mesh.n_tets, "gmsh_mesh_s": mesh_s}
    for name in args.meshes.split(","):
        m, renumber = meshes[name]
        md = build_mesh_model("j2_tet4_anp", m, renumber=renumber)
        for t in (int(x) for x in args.threads.split(",")):
            r = element_benchmark("j2_tet4_anp", m.n_tets, t, steps=args.steps, repeats=REPEATS,
                                  warmup=WARMUP_STEPS, model_dt=md)
            rows[f"{name}_{t}_thread_ns"] = r["ns_per_element_step"]
            rows[f"{name}_{t}_thread_cpu_ns"] = r["cpu_ns_per_element_step"]
            rows[f"{name}_{t}_thread_plastic_fraction"] = r["plastic_fraction"]
            for key, value in whole_step(m, renumber, t, args.steps).items():
                rows[f"whole_step_{name}_{t}_thread_{key}"] = value
    print(json.dumps(rows, indent=1) if args.json else "\n".join(f"{k}: {v:.4g}" for k, v in rows.items()))


def _spread_bits(q: np.ndarray) -> np.ndarray:
    """Each of the low 21 bits of ``q`` (uint64) moved to every third bit position."""
    q = q & np.uint64(0x1FFFFF)
    for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                        (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
        q = (q | (q << np.uint64(shift))) & np.uint64(mask)
    return q


def morton_ordered(mesh):
    """``mesh`` with its nodes in Morton (Z-curve) order and its elements sorted by their two
    smallest new node indices."""
    from mpfem.mesh.core import TetMesh

    p = mesh.points
    lo, span = p.min(axis=0), np.ptp(p, axis=0)
    q = ((p - lo) / np.where(span > 0, span, 1.0) * (2**MORTON_BITS - 1)).astype(np.uint64)
    code = _spread_bits(q[:, 0]) | (_spread_bits(q[:, 1]) << np.uint64(1)) | (_spread_bits(q[:, 2]) << np.uint64(2))
    old = np.argsort(code, kind="stable")  # old[new] = old index
    new = np.empty_like(old)
    new[old] = np.arange(old.size)
    tets = new[mesh.tets]
    key = np.sort(tets, axis=1)
    return TetMesh(p[old], tets[np.lexsort((key[:, 1], key[:, 0]))])


def whole_step(mesh, renumber: bool, threads: int, steps: int) -> dict:
    """The whole step on ``mesh`` (module docstring): ns per element-step all-in and of the
    element forces in the same run, wall and CPU time, their ratio, and the plastic fraction."""
    import numba

    from mpfem.contact.walls import RigidWall
    from mpfem.perf.elements import build_mesh_model, plastic_fraction
    from mpfem.solver.simulation import Simulation

    model, _ = build_mesh_model("j2_tet4_anp", mesh, renumber=renumber)
    X = model.geometry.X
    walls = [RigidWall("bottom", (0, 0, float(X[:, 2].min())), (0, 0, 1)),
             RigidWall("top", (0, 0, float(X[:, 2].max())), (0, 0, -1))]
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    # the solver's own increment: the kernel benchmark's dt (0.9 of the smallest element bound) is
    # above the gmsh cube's critical increment (solver.increment: the element bound is 0.49x
    # unsafe there), harmless for 50 bare steps, an inverted element within 5 steps of a run
    sim = Simulation(model, walls, duration=1.0, max_steps=WARMUP_STEPS, history_every=50, threads=threads)
    sim.run()
    timed = {"wall": 0.0, "cpu": 0.0}
    apply = sim.internal.apply

    def element_forces(*a):
        t0, c0 = time.perf_counter(), time.process_time()
        apply(*a)
        timed["wall"] += time.perf_counter() - t0
        timed["cpu"] += time.process_time() - c0

    sim.internal.apply = element_forces
    sim.max_steps = WARMUP_STEPS + steps
    t0, c0 = time.perf_counter(), time.process_time()
    result = sim.run()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    n = (result.summary["steps"] - WARMUP_STEPS) * model.n_elements
    return {"ns": 1e9 * wall / n, "cpu_ns": 1e9 * cpu / n, "element_ns": 1e9 * timed["wall"] / n,
            "element_cpu_ns": 1e9 * timed["cpu"] / n, "all_in_over_element": wall / timed["wall"],
            "cpu_all_in_over_element": cpu / timed["cpu"], "plastic_fraction": plastic_fraction(result.state)}


if __name__ == "__main__":
    main()
