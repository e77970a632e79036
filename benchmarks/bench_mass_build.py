"""The contact-mass pass, the broad-phase build and the walls of a dense packing (issue 15), each
timed as a run meets it: after the element pass.

    python benchmarks/bench_mass_build.py [--particles 216] [--from-step 4000] [--steps 20]
        [--rounds 30] [--json]

The closed die on ``mpfem packing --n N --seed 1`` with the shipped compaction defaults on one
thread, resumed from the checkpoint at ``--from-step`` (the one bench_narrow.py writes and caches
in results/narrow_n<N>_t1_step<S>/; made once if missing), ``--steps`` more steps, then
``--rounds`` rounds of: the masses and velocities put back to the run's (so that each round's
contact-mass pass grows the same nodes), the element forces (which stream through the model's
arrays and evict the caches, as in a run), then each piece once, timed alone (process CPU time):

- ``contact_mass_apply``: ``ContactMassScaling.apply`` (every term's springs into the node rows,
  the masses grown);
- ``build``: ``BroadPhase.build`` at the state's positions (the same layout each round) and
  ``relayout``: ``ParticleContact._relayout`` after it (slot buffers, slot history carried, the
  scatter's lists); the build's kernels are timed inside it too (``build_parts``);
- ``walls_apply``: the six walls' applies (their shared node-motion pass included), first, as in
  a step; each round is a new increment to the walls (their joint evaluation is made again).

Prints CPU ms per call, median and fastest round, and the layout's and masses' SHA-1 (the same
bits across code versions). The script runs on older code too (``PYTHONPATH`` to an export of
main): the before/after of a change, old and new alternated on a loaded machine.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import statistics
import sys
import time

import numpy as np

from _common import RESULTS, report
from bench_narrow import resumable_copy

#: The build's kernels timed inside it, where the code version has them (module, name).
BUILD_PARTS = (("mpfem.contact.search", "triangle_boxes"), ("mpfem.contact.search", "grid_shape"),
               ("mpfem.contact.search", "grid_fill"), ("mpfem.contact.search", "grid_candidates"),
               ("mpfem.contact.search", "group_by_part"), ("mpfem.contact._kernels", "carry_slots"),
               ("mpfem.contact._kernels", "part_slot_lists"))


def _timed_parts(cpu: dict) -> list:
    """Wrap the BUILD_PARTS functions with CPU timers adding into ``cpu``; returns the undo list."""
    import importlib

    undo = []
    for mod_name, name in BUILD_PARTS:
        mod = importlib.import_module(mod_name)
        f = getattr(mod, name, None)
        if f is None:
            continue

        def timed(*a, _f=f, _k=name):
            c0 = time.process_time()
            out = _f(*a)
            cpu[_k] = cpu.get(_k, 0.0) + time.process_time() - c0
            return out

        setattr(mod, name, timed)
        undo.append((mod, name, f))
    return undo


def run(particles: int, from_step: int, steps: int, rounds: int) -> dict:
    from mpfem.compaction import CompactionSpec, CompactionTest
    from mpfem.perf.scale import packing_path

    packing, _ = packing_path(particles, cache=RESULTS / "packings",
                              progress=lambda m: print(m, file=sys.stderr, flush=True))
    spec = CompactionSpec(packing=packing, threads=1, checkpoint_every=from_step)
    out_dir = resumable_copy(spec, particles, 1, from_step, "bench_mass_build_")
    test = CompactionTest(spec, out_dir=out_dir)
    holder = {}
    build = test.simulation

    def simulation():
        sim = build()
        sim.max_steps = from_step + steps
        holder["sim"] = sim
        return sim

    test.simulation = simulation
    try:
        test.run(resume=True)
    finally:
        shutil.rmtree(out_dir, ignore_errors=True)
    sim = holder["sim"]
    state, model, terms = sim._loop.state, sim.model, sim.terms
    contact = next(t for t in terms if t.name == "contact")
    mass = next(t for t in terms if t.name == "contact_mass")
    walls = [t for t in terms if getattr(t, "kind", "") == "wall"]
    motion = walls[0]._motion
    saved = {"mass": mass.mass.copy(), "inv_mass": mass.inv_mass.copy(), "v": state.v.copy()}

    def new_increment():
        """Forget that the walls evaluated this (step, t): a round is a new increment to them."""
        motion._at = None  # the node-motion pass the first wall makes at each increment
        group = motion._group
        if group is not None:
            group._evaluated = group._skin_done = None
            group._pending = [None] * len(group.walls)
            group._skin_pending = [None] * len(group.walls)

    def walls_apply():
        for w in walls:
            w.apply(model, state)

    # in the order of a step: the walls, then (after the contact) the masses
    pieces = {"walls_apply": walls_apply, "contact_mass_apply": lambda: mass.apply(model, state),
              "build": lambda: contact.search.build(state.x), "relayout": contact._relayout}
    cpu = {k: [] for k in pieces}
    parts: dict = {}
    undo = _timed_parts(parts)
    try:
        for _ in range(rounds):
            mass.mass[:], mass.inv_mass[:], state.v[:] = saved["mass"], saved["inv_mass"], saved["v"]
            new_increment()
            sim.internal.apply(model, state)
            for k, f in pieces.items():
                c0 = time.process_time()
                f()
                cpu[k].append(time.process_time() - c0)
    finally:
        for mod, name, f in undo:
            setattr(mod, name, f)
    bp = contact.search

    def sha(*arrays):
        return hashlib.sha1(b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)).hexdigest()

    return {"particles": particles, "step": int(state.step), "rounds": rounds, "nodes": int(model.n_nodes),
            "slots": bp.n_slots, "candidates": bp.n_candidates, "loadavg": list(os.getloadavg()),
            "cpu_ms_median": {k: 1e3 * statistics.median(v) for k, v in cpu.items()},
            "cpu_ms_fastest": {k: 1e3 * min(v) for k, v in cpu.items()},
            "build_parts_ms_per_build": {k: 1e3 * v / rounds for k, v in parts.items()},
            "sha1_layout": sha(bp.slot_ptr, bp.slot_part, bp.slot_cand_ptr, bp.cand_tri, bp.cand_vtx, contact.hist,
                               contact.slot_slave, contact.part_slot_ptr, contact.part_slot),
            "sha1_masses": sha(mass.mass, mass.inv_mass, state.v)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=216)
    ap.add_argument("--from-step", type=int, default=4000)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=30)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    report(f"mass_build_n{a.particles}", run(a.particles, a.from_step, a.steps, a.rounds), a.json)


if __name__ == "__main__":
    main()
