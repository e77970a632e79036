"""Cost of particle-particle contact on a 27-sphere packing squeezed to contact.

A 3 x 3 x 3 simple-cubic lattice of MCC granules (R = 0.45 mm) placed ``--overlap`` mm into
each other and into six frictionless rigid walls, with an affine squeeze: each granule starts
with velocity -rate * (its centre), the walls move inwards at the matching speed, so that the
54 inter-particle contacts stay closed and loaded while the run is timed. The run is timed per phase: element update
(``InternalForce.apply``: stresses, forces, gather), particle contact (broad phase + narrow
phase + scatter) and the rest (walls, kick-drift, history). Reported: ns per contact (slave)
node per step for the contact, its split into broad-phase rebuilds and narrow phase, and the
share of the step time spent in contact.

    python benchmarks/bench_contact.py [--size 0.09] [--steps 2000] [--friction 0.2] [--threads 1]
                                       [--rate 2000] [--overlap 0.005] [--json]

Target (issue 3): contact costs no more than the element update on the same scene.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def build(size: float, friction: float, rate: float, overlap: float = 0.005):
    from mpfem.contact.penalty import ParticleContact
    from mpfem.contact.walls import RigidWall, WallMotion
    from mpfem.material.base import Elastic
    from mpfem.mesh.primitives import sphere
    from mpfem.solver.model import PartInput, build_model

    R = 0.45
    mat = Elastic(1500.0, 0.35, 1.48e-9, name="mcc")
    ball = sphere(R, size)
    parts = []
    for i in range(3):
        for j in range(3):
            for k in range(3):
                c = (2.0 * R - overlap) * (np.array([i, j, k]) - 1.0)
                parts.append(PartInput(f"p{i}{j}{k}", ball.translated(c), mat, "tet4-anp", velocity=tuple(-rate * c)))
    model = build_model(parts, mass_scaling={"target_dt": 2.0e-8})
    walls = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            n = np.zeros(3)
            n[axis] = -sign
            p = np.zeros(3)
            p[axis] = sign * (3.0 * R - 1.5 * overlap)
            speed = rate * abs(p[axis])
            walls.append(RigidWall(f"w{axis}{'+' if sign > 0 else '-'}", p, n, WallMotion(velocity=n * speed)))
    contact = ParticleContact(friction=friction)
    return model, walls, contact


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=float, default=0.09, help="sphere mesh size (mm)")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--friction", type=float, default=0.2)
    ap.add_argument("--rate", type=float, default=2000.0, help="squeeze rate (1/s): v = -rate x")
    ap.add_argument("--overlap", type=float, default=0.005, help="initial overlap of neighbours (mm)")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    import numba

    from mpfem.solver.simulation import Simulation

    if args.threads:
        numba.set_num_threads(args.threads)
    model, walls, contact = build(args.size, args.friction, args.rate, args.overlap)
    timers = {"element": 0.0, "contact": 0.0, "broad": 0.0}

    def timed(fn, key):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            out = fn(*a, **k)
            timers[key] += time.perf_counter() - t0
            return out
        return wrapper

    def run(steps):
        sim = Simulation(model, walls + [contact], duration=1.0, max_steps=steps, history_every=max(steps, 1))
        sim.internal.apply = timed(sim.internal.apply, "element")
        contact.apply = timed(type(contact).apply.__get__(contact), "contact")

        def bind_and_time(m):
            type(contact).bind(contact, m)
            contact.search.build = timed(contact.search.build, "broad")

        contact.bind = bind_and_time
        t0 = time.perf_counter()
        result = sim.run()
        return result, time.perf_counter() - t0

    run(20)  # compile
    for k in timers:
        timers[k] = 0.0
    result, total = run(args.steps)
    steps = result.summary["steps"]
    s = contact.slaves.size
    rec = contact.record()
    out = {
        "elements": model.n_elements,
        "contact_nodes": int(s),
        "steps": int(steps),
        "threads": numba.get_num_threads(),
        "friction": args.friction,
        "active_pairs_end": int(rec["active_pairs"]),
        "candidates_end": int(rec["candidates"]),
        "broad_phase_builds": int(rec["builds"]),
        "element_ns_per_element_step": 1e9 * timers["element"] / (steps * model.n_elements),
        "contact_ns_per_node_step": 1e9 * timers["contact"] / (steps * s),
        "broad_ns_per_node_step": 1e9 * timers["broad"] / (steps * s),
        "narrow_ns_per_node_step": 1e9 * (timers["contact"] - timers["broad"]) / (steps * s),
        "contact_share_of_step": timers["contact"] / total,
        "element_share_of_step": timers["element"] / total,
        "contact_over_element": timers["contact"] / timers["element"],
        "step_ms": 1e3 * total / steps,
    }
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        for k, v in out.items():
            print(f"{k:32s} {v:.4g}" if isinstance(v, float) else f"{k:32s} {v}")


if __name__ == "__main__":
    main()
