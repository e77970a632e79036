"""J2 tet4-anp element kernel on a gmsh cube, as meshed (gmsh's numbering), renumbered by
mpfem (reverse Cuthill-McKee per part, build_model's default) and in a space-filling-curve
(Morton) order, beside the structured box as numbered and renumbered: ns per element-step on
1 and 2 threads.

    python benchmarks/bench_gmsh.py [--tets 120000] [--step-steps 200] [--threads 1,2] [--json]

The whole step: each mesh between a fixed bottom wall and a top wall pressing 1 % (J2
tet4-anp, Simulation with its history, walls and increment estimator), CPU ns per
element-step over ``--step-steps`` steps (1 thread).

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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tets", type=int, default=120_000)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--step-steps", type=int, default=200)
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
    for name, (m, renumber) in meshes.items():
        md = build_mesh_model("j2_tet4_anp", m, renumber=renumber)
        for t in (int(x) for x in args.threads.split(",")):
            r = element_benchmark("j2_tet4_anp", m.n_tets, t, steps=10, repeats=5, model_dt=md)
            rows[f"{name}_{t}_thread_ns"] = r["ns_per_element_step"]
            rows[f"{name}_{t}_thread_cpu_ns"] = r["cpu_ns_per_element_step"]
        rows[f"whole_step_{name}_1_thread_cpu_ns"] = whole_step(m, renumber, args.step_steps)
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


def whole_step(mesh, renumber: bool, steps: int) -> float:
    """CPU ns per element-step of Simulation steps on ``mesh`` pressed between two walls."""
    import numba

    from mpfem.contact.walls import RigidWall, WallMotion
    from mpfem.perf.elements import material
    from mpfem.solver.model import PartInput, build_model
    from mpfem.solver.simulation import Simulation

    numba.set_num_threads(1)
    model = build_model([PartInput("cube", mesh, material("j2"), "tet4-anp")], renumber=renumber)
    top = float(model.geometry.X[:, 2].max())
    walls = [RigidWall("bottom", (0, 0, 0), (0, 0, 1)),
             RigidWall("top", (0, 0, top), (0, 0, -1), WallMotion(direction=np.array([0, 0, -1.0]), total=0.01 * top,
                                                                   duration=1e-4))]
    sim = Simulation(model, walls, duration=1e-4, max_steps=steps, history_every=50, threads=1)
    c0 = time.process_time()
    result = sim.run()
    return 1e9 * (time.process_time() - c0) / (result.summary["steps"] * model.n_elements)


if __name__ == "__main__":
    main()
