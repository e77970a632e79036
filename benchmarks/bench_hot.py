"""The default compaction job's step outside the element kernel (issue 15): where the time goes,
and the cheaper paths of the walls, the penalty increment and the history rows against the paths
they replace.

    python benchmarks/bench_hot.py --profile [--threads 1] [--steps N] [--json]
    python benchmarks/bench_hot.py --ab [--at-step 6000] [--json]
    python benchmarks/bench_hot.py --crossover [--tets 300,600,1200,2537] [--particles 1,2,4] [--json]
    python benchmarks/bench_hot.py --whole-step-ab [--cube-tets 120000] [--threads-list 1,2] [--json]
    python benchmarks/bench_hot.py --digests OUT [--threads 1]
    python benchmarks/bench_hot.py --cold [--at-step 1500] [--cold-steps 300] [--json]

``--profile``: the job as ``mpfem compact`` runs it (``CompactionTest``, the shipped defaults; all
steps, or the first N), every piece of the step wrapped in a timer (wall clock and process CPU
time, calls): the element kernels, particle contact (pair kernel, scatter, broad phase), the
walls (their Python and their kernel), the history rows (the particle recorder, the terms'
records), the penalty-increment refreshes, the programme, the increment estimate, the element
bound, kick-drift. CPU time is the figure to read on a shared machine (one thread).

``--ab``: the job run to ``--at-step``, then in one process, interleaved (``ROUNDS`` rounds,
medians of CPU time per call): the six walls over their near nodes against the same walls over
every node; ``penalty_increment`` with the kept sums of the walls' springs against a fresh sum;
the history's solid volume (numba pass) against the numpy expression it replaced; the element
centroids of ``particle_measures`` against ``x[tets].mean(axis=1)``; the summary's smallest
element quality (``simulation._min_quality``: the element-parallel ``quality_parts`` against the
numpy expression it replaced) and its reference element bound (kept by the ``Simulation``
against ``element_stable_increments()`` again); the element bound of the step, combined from the
blocks the element kernels scanned (``_kernels.combined_bound``) against the serial scan; and the element forces at that
state for scale. Each pair is checked for the same bits first. ``--ab-threads 2`` runs the
comparison (not the job before it) on 2 threads.

``--crossover``: the whole step on 1 and on 2 threads, interleaved in one process, for small
models (where ``solver.simulation.SERIAL_BELOW_ELEMENTS`` puts the default thread count): a gmsh
cube of each ``--tets`` (renumbered, the J2 tet4-anp elements yielding, two fixed walls: the
scene of bench_gmsh.py's whole step) and the first ``--particles`` granules of the default
packing in the closed die (``perf.step.compaction_model``: walls and particle contact). One
``Simulation`` per thread count, both warmed up by ``CROSSOVER_WARMUP`` steps, then
``CROSSOVER_ROUNDS`` rounds of ``CROSSOVER_BLOCK`` steps on each in turn; a block's time per step
is the time between its first and last force evaluation over the steps between them (the step
loop alone, without the run's set-up and summary); median and fastest block over the rounds. On a
shared machine the fastest block is the one to read for an idle machine's figure: a parallel
region waits for its slowest thread, and a thread the neighbours' load takes off its core for a
time slice stalls the whole step (at load 3-5 on 2 cores the 2-thread median reads 10-100x the
1-thread one on a 700-tet model), while a block that ran while a core was free shows what the
step costs. The two runs are checked for the same bits (positions) at the end.

``--whole-step-ab``: bench_gmsh.py's whole step (a gmsh cube of ``--cube-tets`` tets, renumbered,
J2 tet4-anp yielding, two fixed walls; ``Simulation.run`` continued by ``WHOLE_STEP_STEPS`` steps
at a time, its summary included, the element forces timed inside) with this session's step
(``after``) against the paths it replaced (``before``: the summary's numpy quality and its
element bound computed again, the serial element-bound scan), interleaved in one process, on
each of ``--threads``: all-in over element forces (wall and CPU), median and best of
``WHOLE_STEP_ROUNDS`` rounds.

``--cold``: the default job run to ``--at-step``, then ``--cold-steps`` times: the element forces
(which stream through the model's arrays and evict the caches, as in a run), then each serial
piece of the step once, timed alone (CPU µs per step, mean): the walls' shared node-motion pass,
the six walls' applies, the programme, contact-aware mass scaling, the springs-changed poll,
the penalty increment and the element bound. In a hot loop these pieces read 3-10x cheaper than
inside a run; after the element pass they cost what they cost in the job. The script runs on
older code too (``PYTHONPATH`` to an export of main): the before/after of a change of the step.

``--digests OUT``: the default job (``--threads``) written to the folder OUT, and the SHA-1 of
its final state (x, v, f_int), solver history, macro curve, compaction summary, solver summary
(timings and the threading layer left out) and per-particle rows of compact.h5: the check that
a change of the step kept every bit (run it on the code before and after).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np

#: ``--ab``'s step (past the default job's end: its final state) and ``--cold``'s (contact closed,
#: a third of the way).
AB_AT_STEP = 6000
COLD_AT_STEP = 1500
#: Interleaved rounds of the A/B timing (median).
ROUNDS = 5
#: Calls per round: (walls, penalty increment, history-row pieces, element forces).
CALLS = {"walls": 200, "penalty_increment": 200, "solid_volume": 30, "centroids": 30, "min_quality": 30,
         "element_bound0": 10, "element_bound": 200, "elements": 50}
#: Crossover timing: steps before the timing (elements yielded, contact closed), steps per
#: block, interleaved rounds (median).
CROSSOVER_WARMUP = 40
CROSSOVER_BLOCK = 100
CROSSOVER_ROUNDS = 9
#: Whole-step A/B: steps per timed run (bench_gmsh.py's DEFAULT_STEPS) and interleaved rounds.
WHOLE_STEP_STEPS = 40
WHOLE_STEP_ROUNDS = 5


def _wrap(owner, name: str, timers: dict, key: str | None = None) -> None:
    fn = getattr(owner, name, None)
    if fn is None:  # a piece this version does not have (the profile runs on older code too)
        return
    key = key or name

    def timed(*a, **k):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn(*a, **k)
        row = timers.setdefault(key, [0.0, 0.0, 0])
        row[0] += time.perf_counter() - t0
        row[1] += time.process_time() - c0
        row[2] += 1
        return out

    setattr(owner, name, timed)


def _job(threads: int, max_steps: int, holder: dict):
    from mpfem.compaction import CompactionSpec, CompactionTest

    test = CompactionTest(CompactionSpec(threads=threads))
    build = test.simulation

    def simulation():
        sim = build()
        if max_steps:
            sim.max_steps = max_steps
        holder["sim"] = sim
        return sim

    test.simulation = simulation
    return test


def profile(threads: int, max_steps: int) -> dict:
    import numba

    import mpfem.compaction.particles as particles
    import mpfem.contact._kernels as contact_kernels
    import mpfem.contact._wall_kernels as wall_kernels
    import mpfem.solver._kernels as solver_kernels
    import mpfem.solver.contact_mass as contact_mass
    import mpfem.solver.simulation as simulation
    import mpfem.solver.terms as terms
    from mpfem.compaction.programme import ProgrammeControl
    from mpfem.contact.penalty import ParticleContact
    from mpfem.contact.search import BroadPhase
    from mpfem.contact.walls import RigidWall
    from mpfem.solver.contact_mass import ContactMassScaling

    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    timers: dict = {}
    for name in ("j2_forces", "elastic_forces", "element_volumes", "nodal_pressures", "gather_internal", "kick_drift",
                 "min_increment", "combined_bound"):
        _wrap(solver_kernels, name, timers)
    _wrap(terms, "stable_increment", timers, "increment_estimate")
    _wrap(simulation, "penalty_increment", timers)
    _wrap(contact_kernels, "pair_forces", timers)
    _wrap(contact_kernels, "scatter", timers)
    _wrap(wall_kernels, "wall_frictionless", timers, "walls_kernel")
    _wrap(wall_kernels, "walls_frictionless", timers, "walls_kernel")
    _wrap(wall_kernels, "add_skin_springs", timers, "walls_skin_springs")
    _wrap(contact_mass, "add_near_springs", timers, "walls_skin_springs")  # what add_skin_springs replaced
    _wrap(ContactMassScaling, "apply", timers, "contact_mass_apply")
    _wrap(simulation.Simulation, "_steps", timers, "loop")
    _wrap(BroadPhase, "update", timers, "broad_phase_update")
    _wrap(BroadPhase, "build", timers, "broad_phase_build")
    _wrap(RigidWall, "apply", timers, "walls_apply")
    _wrap(ParticleContact, "apply", timers, "contact_apply")
    _wrap(particles.ParticleRecorder, "record", timers, "history_particle_rows")
    _wrap(simulation._History, "append", timers, "history_term_records")
    _wrap(ProgrammeControl, "apply", timers, "programme_apply")
    holder: dict = {}
    test = _job(threads, max_steps, holder)
    t0, c0 = time.perf_counter(), time.process_time()
    result = test.run()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    s = result.summary
    steps, tets = int(s["steps"]), int(s["elements"])
    element = sum(timers.get(k, [0, 0])[1] for k in ("j2_forces", "elastic_forces", "element_volumes",
                                                      "nodal_pressures", "gather_internal"))
    return {"threads": threads, "steps": steps, "tets": tets, "wall_s": wall, "cpu_s": cpu,
            "element_cpu_s": element, "element_cpu_ns_per_element_step": 1e9 * element / (steps * tets),
            "all_in_cpu_ns_per_element_step": 1e9 * cpu / (steps * tets), "cpu_all_in_over_element": cpu / element,
            "axial_stress_final": s.get("axial_stress_final"), "loadavg": list(os.getloadavg()),
            "pieces": {k: {"wall_s": v[0], "cpu_s": v[1], "calls": v[2]}
                       for k, v in sorted(timers.items(), key=lambda kv: -kv[1][1])}}


def ab(at_step: int, threads: int = 1) -> dict:
    import numba

    from mpfem.compaction.programme import current_solid_volume
    from mpfem.solver import _kernels as solver_kernels
    from mpfem.solver.simulation import _min_quality, _min_quality_numpy, penalty_increment
    holder: dict = {}
    _job(1, at_step, holder).run()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    sim = holder["sim"]
    state, model = sim._loop.state, sim.model
    walls = [t for t in sim.terms if getattr(t, "kind", "") == "wall"]
    tets = model.geometry.tets

    def walls_near():
        for w in walls:
            w.apply(model, state)

    def walls_every_node():
        for w in walls:
            shared, w._motion = w._motion, None
            w.apply(model, state)
            w._motion = shared

    changed = [t.name == "contact" for t in sim.terms]  # the usual refresh: the contact's rows grew

    def increment_kept_sums():
        return penalty_increment(model, sim.terms, sim._increment_cache, sim.dt_safety, changed)

    def increment_fresh_sum():
        return penalty_increment(model, sim.terms, {"static": sim._increment_cache["static"]}, sim.dt_safety)

    def volume_numpy():
        p = state.x[tets]
        return float(np.einsum("ij,ij->i", p[:, 1] - p[:, 0], np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0])).sum()
                     / 6.0)

    def volume_kernel():
        return current_solid_volume(model, state)

    def centroids_mean():
        return state.x[tets].mean(axis=1)

    def centroids_gathers():
        x = state.x
        return (x[tets[:, 0]] + x[tets[:, 1]] + x[tets[:, 2]] + x[tets[:, 3]]) / 4.0

    def quality_numpy():
        return _min_quality_numpy(model, state)

    def quality_kernel():
        return _min_quality(model, state)

    def bound0_again():
        return float(model.element_stable_increments().min())

    kept = bound0_again()

    def bound0_kept():
        return kept

    def bound_serial():
        return solver_kernels.min_increment(state.elem_dt)

    def bound_blocks():  # the blocks of the last element pass (elements() below, run first)
        return solver_kernels.combined_bound(state.elem_dt, sim.internal._bound_low, sim.internal._bound_at)

    def elements():
        sim.internal.apply(model, state)

    force = state.force.copy()
    walls_near()
    f_near = state.force.copy()
    state.force[:] = force
    walls_every_node()
    same = {"walls": bool(np.array_equal(state.force, f_near)),
            "penalty_increment": increment_kept_sums() == increment_fresh_sum(),
            "solid_volume": volume_numpy() == volume_kernel(),
            "centroids": bool(np.array_equal(centroids_mean(), centroids_gathers())),
            "min_quality": quality_numpy() == quality_kernel(), "element_bound0": bound0_again() == bound0_kept(),
            "element_bound": bound_serial() == bound_blocks()}
    pairs = {"walls": (walls_every_node, walls_near), "penalty_increment": (increment_fresh_sum, increment_kept_sums),
             "solid_volume": (volume_numpy, volume_kernel), "centroids": (centroids_mean, centroids_gathers),
             "min_quality": (quality_numpy, quality_kernel), "element_bound0": (bound0_again, bound0_kept),
             "element_bound": (bound_serial, bound_blocks), "elements": (elements, elements)}
    samples = {k: ([], []) for k in pairs}
    for _ in range(ROUNDS):
        for key, fns in pairs.items():
            for j, fn in enumerate(fns):
                c0 = time.process_time()
                for _ in range(CALLS[key]):
                    fn()
                samples[key][j].append(1e6 * (time.process_time() - c0) / CALLS[key])
    out = {key: {"before_cpu_us": statistics.median(a), "after_cpu_us": statistics.median(b),
                 "same_bits": same.get(key)} for key, (a, b) in samples.items()}
    return {"at_step": at_step, "threads": numba.get_num_threads(), "per_call": out, "loadavg": list(os.getloadavg())}


def _interleaved(make_sim) -> dict:
    """Per-step wall and CPU time (us) of two runs made by ``make_sim(threads)``, on 1 and on 2
    threads, interleaved (module docstring), and whether they kept the same bits."""
    stamps: dict = {}
    sims = {}
    for t in (1, 2):
        sim = make_sim(t)
        sim.max_steps = CROSSOVER_WARMUP
        forces = sim._forces

        def timed_forces(state, forces=forces, t=t):
            forces(state)
            stamps[t].append((time.perf_counter(), time.process_time()))

        sim._forces = timed_forces
        stamps[t] = []
        sim.run()
        sims[t] = sim
    samples = {t: ([], []) for t in sims}
    for _ in range(CROSSOVER_ROUNDS):
        for t, sim in sims.items():
            stamps[t] = []
            sim.max_steps += CROSSOVER_BLOCK
            sim.run()
            (w0, c0), (w1, c1) = stamps[t][0], stamps[t][-1]
            n = len(stamps[t]) - 1
            samples[t][0].append(1e6 * (w1 - w0) / n)
            samples[t][1].append(1e6 * (c1 - c0) / n)
    wall = {t: statistics.median(a) for t, (a, _) in samples.items()}
    fastest = {t: min(a) for t, (a, _) in samples.items()}
    cpu = {t: statistics.median(b) for t, (_, b) in samples.items()}
    s1, s2 = sims[1]._loop.state, sims[2]._loop.state
    return {"elements": sims[1].model.n_elements, "steps": int(s1.step),
            "step_us_1_thread": wall[1], "step_us_2_threads": wall[2], "speedup_2_threads": wall[1] / wall[2],
            "fastest_step_us_1_thread": fastest[1], "fastest_step_us_2_threads": fastest[2],
            "fastest_speedup_2_threads": fastest[1] / fastest[2],
            "cpu_step_us_1_thread": cpu[1], "cpu_step_us_2_threads": cpu[2],
            "wall_samples_us": {str(t): a for t, (a, _) in samples.items()},
            "same_bits": bool(s1.step == s2.step and np.array_equal(s1.x, s2.x)), "loadavg": list(os.getloadavg())}


def crossover(tets: list[int], particles: list[int]) -> dict:
    """``--crossover`` (module docstring): rows per gmsh cube and per packing subset."""
    from mpfem.contact.walls import RigidWall
    from mpfem.perf.elements import build_mesh_model, gmsh_cube
    from mpfem.perf.step import compaction_model
    from mpfem.solver.simulation import Simulation

    rows = []
    for n in tets:
        model, _ = build_mesh_model("j2_tet4_anp", gmsh_cube(n))
        X = model.geometry.X

        def cube(threads, model=model, X=X):
            walls = [RigidWall("bottom", (0, 0, float(X[:, 2].min())), (0, 0, 1)),
                     RigidWall("top", (0, 0, float(X[:, 2].max())), (0, 0, -1))]
            return Simulation(model, walls, duration=1.0, history_every=50, threads=threads)

        rows.append({"scene": f"gmsh cube, {n} tets asked, two walls", **_interleaved(cube)})
    for n in particles:
        def packing(threads, n=n):
            model, terms, _ = compaction_model(max_particles=n)
            return Simulation(model, terms, duration=1.0, history_every=20, threads=threads)

        rows.append({"scene": f"default packing, first {n} granule(s), closed die, contact", **_interleaved(packing)})
    return {"rows": rows}


def whole_step_ab(n_tets: int, threads: list[int]) -> dict:
    """``--whole-step-ab`` (module docstring)."""
    import numba

    import mpfem.solver.simulation as simulation
    from mpfem.contact.walls import RigidWall
    from mpfem.perf.elements import build_mesh_model, gmsh_cube
    from mpfem.solver.simulation import Simulation

    model, _ = build_mesh_model("j2_tet4_anp", gmsh_cube(n_tets))
    X = model.geometry.X
    after_quality = simulation._min_quality

    def variant(before: bool, sim) -> None:
        simulation._min_quality = simulation._min_quality_numpy if before else after_quality
        sim.internal.block_bound = not before
        if before:
            sim._element_bound0 = None  # computed again at every summary, as before

    rows = {}
    try:
        for t in threads:
            numba.set_num_threads(min(t, numba.config.NUMBA_NUM_THREADS))
            sims, samples = {}, {}
            for name in ("before", "after"):
                walls = [RigidWall("bottom", (0, 0, float(X[:, 2].min())), (0, 0, 1)),
                         RigidWall("top", (0, 0, float(X[:, 2].max())), (0, 0, -1))]
                sim = Simulation(model, walls, duration=1.0, max_steps=WHOLE_STEP_STEPS, history_every=50, threads=t)
                variant(name == "before", sim)
                sim.run()
                timed = {"wall": 0.0, "cpu": 0.0}
                apply = sim.internal.apply

                def element_forces(*a, apply=apply, timed=timed):
                    t0, c0 = time.perf_counter(), time.process_time()
                    apply(*a)
                    timed["wall"] += time.perf_counter() - t0
                    timed["cpu"] += time.process_time() - c0

                sim.internal.apply = element_forces
                sims[name] = (sim, timed)
                samples[name] = ([], [])
            for _ in range(WHOLE_STEP_ROUNDS):
                for name, (sim, timed) in sims.items():
                    variant(name == "before", sim)
                    timed["wall"] = timed["cpu"] = 0.0
                    sim.max_steps += WHOLE_STEP_STEPS
                    t0, c0 = time.perf_counter(), time.process_time()
                    sim.run()
                    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                    samples[name][0].append(wall / timed["wall"])
                    samples[name][1].append(cpu / timed["cpu"])
            a, b = sims["before"][0]._loop.state, sims["after"][0]._loop.state
            rows[str(t)] = {name: {"all_in_over_element": statistics.median(w), "best_all_in_over_element": min(w),
                                   "cpu_all_in_over_element": statistics.median(c)}
                            for name, (w, c) in samples.items()}
            rows[str(t)]["same_bits"] = bool(np.array_equal(a.x, b.x))
    finally:
        simulation._min_quality = after_quality
    return {"tets": model.n_elements, "threads": rows, "loadavg": list(os.getloadavg())}


#: Summary keys that are timings, not results (left out of the digests).
TIMING_KEYS = ("wall_s", "solver_wall_s", "elapsed_s", "cpu_s", "threading_layer")


def cold(at_step: int, steps: int) -> dict:
    """``--cold`` (module docstring)."""
    from mpfem.solver import simulation

    holder: dict = {}
    _job(1, at_step, holder).run()
    sim = holder["sim"]
    state, model, terms = sim._loop.state, sim.model, sim.terms
    walls = [t for t in terms if getattr(t, "kind", "") == "wall"]
    control = next(t for t in terms if t.name == "programme")
    mass = next((t for t in terms if t.name == "contact_mass"), None)
    motion = walls[0]._motion

    def moved():
        motion._at = None  # the pass the first wall makes at each increment
        motion.moved(state)

    pieces = {"walls_node_motion_pass": moved, "six_walls_apply": lambda: [w.apply(model, state) for w in walls],
              "programme_apply": lambda: control.apply(model, state),
              "contact_mass_apply": (lambda: mass.apply(model, state)) if mass is not None else None,
              "springs_changed": lambda: [getattr(t, "springs_changed", bool)() for t in terms],
              "penalty_increment": lambda: simulation.penalty_increment(model, terms, sim._increment_cache,
                                                                        sim.dt_safety, [True] * len(terms)),
              "element_bound": lambda: sim.internal.stable_dt(state)}
    pieces = {k: f for k, f in pieces.items() if f is not None}
    cpu = dict.fromkeys(pieces, 0.0)
    for _ in range(steps):
        sim.internal.apply(model, state)
        for k, f in pieces.items():
            c0 = time.process_time()
            f()
            cpu[k] += time.process_time() - c0
    return {"at_step": at_step, "steps": steps, "loadavg": list(os.getloadavg()),
            "cpu_us_per_step": {k: 1e6 * v / steps for k, v in cpu.items()}}


def digests(out_dir: str, threads: int) -> dict:
    """``--digests`` (module docstring)."""
    import hashlib

    import h5py

    from mpfem.compaction import CompactionSpec, CompactionTest

    c0 = time.process_time()
    r = CompactionTest(CompactionSpec(threads=threads), out_dir=out_dir).run()

    def walk(prefix, v, acc):
        if isinstance(v, dict):
            for k in sorted(v):
                if k not in TIMING_KEYS:
                    walk(f"{prefix}/{k}", v[k], acc)
        elif isinstance(v, (list, tuple)) and v and isinstance(v[0], (dict, list, tuple)):
            for i, item in enumerate(v):
                walk(f"{prefix}[{i}]", item, acc)
        else:
            a = np.asarray(v)
            acc.append(prefix.encode() + (repr(v).encode() if a.dtype.kind in "OUS" else a.tobytes()))

    def sha(obj):
        acc: list = []
        walk("", obj, acc)
        return hashlib.sha1(b"".join(acc)).hexdigest()

    state = r.result.state
    out = {"state": sha({"x": state.x, "v": state.v, "fint": state.fint}), "history": sha(r.result.history),
           "macro": sha(r.macro), "summary": sha(r.summary), "solver_summary": sha(r.result.summary)}
    rows: list = []
    with h5py.File(f"{out_dir}/compact.h5") as f:
        f.visititems(lambda name, obj: rows.append(name.encode() + obj[()].tobytes())
                     if isinstance(obj, h5py.Dataset) and "particles" in name else None)
    out["particle_rows"] = hashlib.sha1(b"".join(rows)).hexdigest()
    return {**out, "threads": threads, "steps": int(r.result.summary["steps"]), "cpu_s": time.process_time() - c0,
            "loadavg": list(os.getloadavg())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--ab", action="store_true")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=0, help="profile the first N steps only (0: the whole job)")
    ap.add_argument("--at-step", type=int, default=None, help="--ab: 6000 (the whole job), --cold: COLD_AT_STEP")
    ap.add_argument("--ab-threads", type=int, default=1, help="--ab: threads of the timed comparison")
    ap.add_argument("--crossover", action="store_true")
    ap.add_argument("--tets", default="300,600,1200,2537", help="--crossover: gmsh cube sizes")
    ap.add_argument("--particles", default="1,2,4", help="--crossover: granules of the default packing")
    ap.add_argument("--digests", metavar="OUT", help="the default job's SHA-1 digests (module docstring)")
    ap.add_argument("--whole-step-ab", action="store_true")
    ap.add_argument("--threads-list", default="1,2", help="--whole-step-ab: thread counts")
    ap.add_argument("--cube-tets", type=int, default=120_000, help="--whole-step-ab: tets asked of gmsh")
    ap.add_argument("--cold", action="store_true")
    ap.add_argument("--cold-steps", type=int, default=300)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    out = {}
    if args.cold:
        out["cold"] = cold(args.at_step or COLD_AT_STEP, args.cold_steps)
    if args.crossover:
        out["crossover"] = crossover([int(v) for v in args.tets.split(",") if v],
                                     [int(v) for v in args.particles.split(",") if v])
    if args.digests:
        out["digests"] = digests(args.digests, args.threads)
    if args.whole_step_ab:
        out["whole_step_ab"] = whole_step_ab(args.cube_tets, [int(v) for v in args.threads_list.split(",")])
    if args.profile or not (args.ab or args.crossover or args.whole_step_ab or args.digests or args.cold):
        out["profile"] = profile(args.threads, args.steps)
    if args.ab:
        out["ab"] = ab(args.at_step or AB_AT_STEP, args.ab_threads)
    if args.json:
        print(json.dumps(out, indent=1, default=float))
        return
    if "profile" in out:
        p = out["profile"]
        print(f"{p['steps']} steps, {p['tets']} tets, {p['threads']} thread(s): wall {p['wall_s']:.1f} s, "
              f"CPU {p['cpu_s']:.1f} s, element kernels {p['element_cpu_ns_per_element_step']:.0f} CPU ns per "
              f"element-step, all-in {p['all_in_cpu_ns_per_element_step']:.0f} "
              f"({p['cpu_all_in_over_element']:.2f}x), load {p['loadavg']}")
        for k, v in p["pieces"].items():
            print(f"  {k:24s} CPU {v['cpu_s']:8.3f} s  wall {v['wall_s']:8.3f} s  calls {v['calls']:7d}")
    if "crossover" in out:
        for r in out["crossover"]["rows"]:
            print(f"{r['scene']}: {r['elements']} tets, step (median) {r['step_us_1_thread']:.1f} us on 1 thread, "
                  f"{r['step_us_2_threads']:.1f} us on 2 ({r['speedup_2_threads']:.2f}x), fastest block "
                  f"{r['fastest_step_us_1_thread']:.1f} / {r['fastest_step_us_2_threads']:.1f} us "
                  f"({r['fastest_speedup_2_threads']:.2f}x), CPU "
                  f"{r['cpu_step_us_1_thread']:.1f} / {r['cpu_step_us_2_threads']:.1f} us, same bits "
                  f"{r['same_bits']}, load {r['loadavg']}")
    if "digests" in out:
        print(json.dumps(out["digests"], indent=1))
    if "cold" in out:
        c = out["cold"]
        print(f"at step {c['at_step']}, after the element forces, CPU us per step (mean of {c['steps']}), "
              f"load {c['loadavg']}:")
        for k, v in c["cpu_us_per_step"].items():
            print(f"  {k:24s} {v:8.1f}")
    if "whole_step_ab" in out:
        w = out["whole_step_ab"]
        for t, r in w["threads"].items():
            print(f"whole step, {w['tets']} tets, {t} thread(s), all-in over element (median / best wall, median CPU): "
                  + "; ".join(f"{k} {v['all_in_over_element']:.3f} / {v['best_all_in_over_element']:.3f}, "
                              f"{v['cpu_all_in_over_element']:.3f}" for k, v in r.items() if k != "same_bits")
                  + f"; same bits {r['same_bits']}, load {w['loadavg']}")
    if "ab" in out:
        a = out["ab"]
        print(f"at step {a['at_step']}, {a['threads']} thread(s), CPU us per call (median of {ROUNDS}), "
              f"load {a['loadavg']}:")
        for k, v in a["per_call"].items():
            print(f"  {k:18s} before {v['before_cpu_us']:9.1f}  after {v['after_cpu_us']:9.1f}  "
                  f"same bits: {v['same_bits']}")


if __name__ == "__main__":
    main()
