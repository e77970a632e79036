"""The narrow phase's cost per visited slot (issue 15): the closed die on a packing of
``--particles`` granules (``mpfem packing --n N --seed 1``, cached as by bench_scale.py), the
shipped compaction defaults, ``--steps`` steps, the pair kernel (``contact._kernels.pair_forces``)
timed at every call (process CPU time; one thread is the figure that does not grow with the
neighbours' load). Prints per run: slot-steps, visited slots (the "active" narrow phase skips the
slots it proves clear), candidate facets per visited slot, CPU ns per visited slot and per
candidate facet of a visited slot, and the same figures after ``--skip`` of the steps (past the
first build's cold caches and the numba compilation, which the first call's time holds). The
scatter (``contact._kernels.scatter``: every slot's forces and springs onto the nodes) is timed
at every call too: CPU ns per slot (it walks every slot, visited or not), under ``scatter``.

    python benchmarks/bench_narrow.py [--particles 216] [--from-step 4000] [--steps 300] [--skip 0.25]
        [--threads 1] [--replay 20] [--json]

``--from-step S``: the steps measured follow step S of the run (resumed from a checkpoint at S,
written once by a run to S and cached in results/; 0: from the start, where the packing is still
loose and few slots are visited).

``--replay R``: the run's last call of the kernel is made R more times, its mutable buffers
restored before each call to what they held before it (the same visited slots each time), the median CPU ns
per visited slot of those calls: the kernel's own cost with warm caches, beside the in-run figure
(where the element pass has evicted them); the scatter's last call likewise (it reads the slot
buffers and adds to the forces and rows, so it is called again as it is). The script runs on older code too (``PYTHONPATH`` to
an export of main): the before/after of a change of the kernel.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import RESULTS, report

#: The in-run figures are taken again after this fraction of the steps (compilation and the first
#: build's cold pass are in the first call).
DEFAULT_SKIP = 0.25
#: The measured steps start here (the die has closed on the packing: at step 300 of the 216-particle
#: run 0.3 % of the slots are visited); the run to it is made once and its checkpoint cached in
#: results/narrow_n<N>_t<threads>_step<S>/ (0: from the start).
DEFAULT_FROM_STEP = 4000
#: The slot buffers ``pair_forces`` writes (restored before each replayed call).
MUTABLE = ("hist", "p_near", "p_tri", "p_w", "p_f", "p_fn", "p_g", "p_k", "p_e", "p_d", "p_dw", "p_clear", "p_rel",
           "p_eval")


def _counts(term) -> tuple[int, int, int]:
    """(slots, visited slots, candidate facets of the visited slots) of the term's last call."""
    bp = term.search
    n_cand = np.diff(bp.slot_cand_ptr)
    if term.p_clear.size:
        visited = term.p_eval != 0
        return bp.n_slots, int(np.count_nonzero(visited)), int(n_cand[visited].sum())
    return bp.n_slots, bp.n_slots, int(n_cand.sum())


def resumable_copy(spec, particles: int, threads: int, from_step: int, prefix: str) -> Path:
    """A temporary run folder holding the checkpoint of ``spec`` at step from_step (made once and
    cached in results/narrow_n<particles>_t<threads>_step<from_step>/), to resume from."""
    cache = RESULTS / f"narrow_n{particles}_t{threads}_step{from_step}"
    _checkpoint(spec, cache, from_step)
    out_dir = Path(tempfile.mkdtemp(prefix=prefix))
    for name in ("checkpoint.h5", "compaction.json"):
        shutil.copy(cache / name, out_dir / name)
    return out_dir


def _checkpoint(spec, folder: Path, from_step: int) -> None:
    """The run of ``spec`` to step from_step, its checkpoint and compaction.json in folder (once)."""
    from mpfem.compaction import CompactionTest

    if (folder / "checkpoint.h5").is_file():
        return
    print(f"[bench_narrow] the run to step {from_step} (once): {folder}", file=sys.stderr, flush=True)
    test = CompactionTest(spec, out_dir=folder)
    build = test.simulation

    def simulation():
        sim = build()
        sim.max_steps = from_step
        return sim

    test.simulation = simulation
    test.run()


def run(particles: int, steps: int, threads: int, skip: float, replay: int, from_step: int) -> dict:
    import numba

    from mpfem.compaction import CompactionSpec, CompactionTest
    from mpfem.contact import _kernels as CK
    from mpfem.perf.scale import packing_path

    # this checkout's cache (also for older code on PYTHONPATH: the same spec text, so the same checkpoint)
    packing, _ = packing_path(particles, cache=RESULTS / "packings",
                              progress=lambda m: print(m, file=sys.stderr, flush=True))
    threads = min(threads, numba.config.NUMBA_NUM_THREADS)
    numba.set_num_threads(threads)
    spec = CompactionSpec(packing=packing, threads=threads, checkpoint_every=from_step or 0)
    out_dir = resumable_copy(spec, particles, threads, from_step, "bench_narrow_") if from_step > 0 else None
    test = CompactionTest(spec, out_dir=out_dir)
    kernel = CK.pair_forces
    scatter = CK.scatter
    calls: list[tuple[float, int, int, int]] = []  # (cpu s, slots, visited, candidates) per call
    scatters: list[tuple[float, int]] = []  # (cpu s, slots) per call of the scatter
    holder = {}

    def timed(*a):
        if replay > 0 and len(calls) >= steps - 2:  # the buffers before the run's last call
            holder["saved"] = {name: getattr(holder["term"], name).copy() for name in MUTABLE}
        c0 = time.process_time()
        kernel(*a)
        calls.append((time.process_time() - c0, *_counts(holder["term"])))
        holder["args"] = a

    def timed_scatter(*a):
        c0 = time.process_time()
        out = scatter(*a)
        scatters.append((time.process_time() - c0, holder["term"].search.n_slots))
        holder["scatter_args"] = a
        return out

    build = test.simulation

    def simulation():
        sim = build()
        sim.max_steps = from_step + steps
        holder["term"] = next(t for t in sim.terms if t.name == "contact")
        return sim

    test.simulation = simulation
    CK.pair_forces = timed
    CK.scatter = timed_scatter
    try:
        test.run(resume=from_step > 0)
    finally:
        CK.pair_forces = kernel
        CK.scatter = scatter
        if out_dir is not None:
            shutil.rmtree(out_dir, ignore_errors=True)
    term = holder["term"]
    out = {"particles": particles, "threads": threads, "from_step": from_step, "steps": steps, "calls": len(calls),
           "narrow_phase": term.narrow_phase, "surface_nodes": int(term.slaves.size),
           "facets": int(term.tris.shape[0]), "slots_final": term.search.n_slots,
           "candidates_final": term.search.n_candidates}
    first = int(skip * len(calls))
    for label, rows in (("all", calls), ("late", calls[first:])):
        cpu = sum(r[0] for r in rows)
        slots = sum(r[1] for r in rows)
        visited = sum(r[2] for r in rows)
        cand = sum(r[3] for r in rows)
        out[label] = {"calls": len(rows), "cpu_s": cpu, "slot_steps": slots, "visited": visited,
                      "visited_share": visited / max(slots, 1), "candidates_per_visit": cand / max(visited, 1),
                      "cpu_ns_per_visit": 1e9 * cpu / max(visited, 1), "cpu_ns_per_candidate": 1e9 * cpu / max(cand, 1)}
    first = int(skip * len(scatters))
    out["scatter"] = {}
    for label, rows in (("all", scatters), ("late", scatters[first:])):
        cpu = sum(r[0] for r in rows)
        slots = sum(r[1] for r in rows)
        out["scatter"][label] = {"calls": len(rows), "cpu_s": cpu, "slot_steps": slots,
                                 "cpu_ns_per_slot": 1e9 * cpu / max(slots, 1)}
    # the positions at the last call and the slots' nearest facets: the same bits before and after a change
    out["x_sha1"] = hashlib.sha1(np.ascontiguousarray(holder["args"][1]).tobytes()).hexdigest()
    out["p_near_sha1"] = hashlib.sha1(term.p_near.tobytes()).hexdigest()
    seen = term.p_eval != 0 if term.p_clear.size else np.ones(term.search.n_slots, dtype=bool)
    zeros = np.count_nonzero(term.p_w[seen & (term.p_near >= 0)] == 0.0, axis=1)  # 0 face, 1 edge, 2 vertex
    acting = term.p_tri[seen] >= 0
    out["last_call"] = {"visited": int(seen.sum()), "acting_share": float(acting.mean()) if seen.any() else 0.0,
                        "nearest_at_face": float(np.mean(zeros == 0)), "nearest_at_edge": float(np.mean(zeros == 1)),
                        "nearest_at_vertex": float(np.mean(zeros == 2))}
    if replay > 0:
        saved = holder["saved"]
        times = []
        visited = cand = 0
        for _ in range(replay):
            for name in MUTABLE:
                getattr(term, name)[...] = saved[name]
            c0 = time.process_time()
            kernel(*holder["args"])
            times.append(time.process_time() - c0)
            _, visited, cand = _counts(term)
        med = statistics.median(times)
        out["replay"] = {"calls": replay, "visited": visited, "candidates_per_visit": cand / max(visited, 1),
                         "cpu_ns_per_visit_median": 1e9 * med / max(visited, 1),
                         "cpu_ns_per_candidate_median": 1e9 * med / max(cand, 1),
                         "cpu_ns_per_visit_best": 1e9 * min(times) / max(visited, 1)}
        times = []
        for _ in range(replay):
            c0 = time.process_time()
            scatter(*holder["scatter_args"])
            times.append(time.process_time() - c0)
        slots = term.search.n_slots
        out["scatter"]["replay"] = {"calls": replay, "slots": slots,
                                    "cpu_ns_per_slot_median": 1e9 * statistics.median(times) / max(slots, 1),
                                    "cpu_ns_per_slot_best": 1e9 * min(times) / max(slots, 1)}
    out["loadavg"] = list(os.getloadavg())
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=216)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--skip", type=float, default=DEFAULT_SKIP)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--replay", type=int, default=20)
    ap.add_argument("--from-step", type=int, default=DEFAULT_FROM_STEP)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    report(f"narrow_{args.particles}_{args.threads}",
           run(args.particles, args.steps, args.threads, args.skip, args.replay, args.from_step), args.json)


if __name__ == "__main__":
    main()
