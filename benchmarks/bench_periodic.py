"""Cost per step of the periodic cell against the wall cell, on a small lattice.

Runs the same simple-cubic lattice of elastic spheres (``--cells N`` per edge, radius 0.5 mm,
spacing 1 mm: the spheres touch their neighbours, their images and the walls from the start, ``--mesh-size``)
for ``--steps`` increments of a closed-die compaction in the wall cell and in the periodic cell,
and prints the CPU time per step of each (``time.process_time``: the machine is shared), their
ratio, the CPU time per step spent in the periodic contact term, and a digest of the periodic
run's final positions and velocities (equal digests before and after a change: same bits).

    python benchmarks/bench_periodic.py [--cells 2] [--mesh-size 0.2] [--steps 1500] [--json]
"""

from __future__ import annotations

import argparse
import hashlib
import time

from _common import report

#: Lattice spacing (mm) against the 0.5 mm radius: touching, every contact a candidate at once.
SPACING = 1.0


def run(cell: str, packing, steps: int) -> dict:
    """CPU seconds per step of ``steps`` increments (after a first, compiling, step) and the
    contact term's share; the final state's digest."""
    from mpfem.compaction import CompactionSpec, CompactionTest

    spec = CompactionSpec(cell=cell, path="closed-die", to_density=0.9, model="elastic", friction=0.0,
                          history_every=100)
    test = CompactionTest(spec, packing=packing)
    sim = test.simulation()
    test._terms, test._control = sim.terms, next(t for t in sim.terms if t.name == "programme")  # as run() does
    contact = next(t for t in sim.terms if t.name == "contact")
    spent = [0.0]
    inner = contact.apply

    def timed(model, state):
        t0 = time.process_time()
        inner(model, state)
        spent[0] += time.process_time() - t0

    contact.apply = timed
    sim.max_steps = 1
    sim.run()  # compile
    spent[0] = 0.0
    sim.max_steps = steps
    t0 = time.process_time()
    result = sim.run()
    cpu = time.process_time() - t0
    n = result.summary["steps"]
    digest = hashlib.sha256(result.state.x.tobytes() + result.state.v.tobytes()).hexdigest()[:16]
    return {"cpu_s_per_step": cpu / n, "contact_cpu_s_per_step": spent[0] / n, "steps": n, "digest": digest}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=2)
    ap.add_argument("--mesh-size", type=float, default=0.2)
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from mpfem.mesh.lattice import lattice_packing

    packing = lattice_packing("sc", args.cells, 0.5, SPACING, args.mesh_size)
    walls = run("walls", packing, args.steps)
    periodic = run("periodic", packing, args.steps)
    report("bench_periodic", {
        "particles": len(packing.particles), "mesh_size": args.mesh_size, "walls": walls, "periodic": periodic,
        "periodic_over_walls_per_step": periodic["cpu_s_per_step"] / walls["cpu_s_per_step"],
    }, as_json=args.json)


if __name__ == "__main__":
    main()
