"""The per-step contact passes made parallel in session 7 (``scatter``, ``part_motion``,
``max_displacement2``, ``grow_masses``), each timed on 1 and on 2 threads, interleaved in one
process, on synthetic arrays of the sizes of the 1,000-particle run at its end.

    python benchmarks/bench_contact_passes.py [--parts 1000] [--rounds 15] [--json]

Sizes (docs/performance.md, "Idle-machine measurement after session 6": 1,000 particles, 215,701
nodes, 162,000 surface nodes, 158,091 pair slots at the end): ``--parts`` parts of NODES_PER_PART
nodes numbered part by part (as a model numbers them), SURFACE_PER_PART of them on the surface,
SLOTS_PER_SURFACE_NODE slots per surface node on average against the parts next in the
numbering (neighbours), random nearest facets, weights and forces, ACTING_SHARE of the slots
acting. Each pass runs once per round on each thread count in turn; the figure is the fastest
round (on a shared machine the least disturbed one) and the median, wall clock, microseconds per
call (the kernel call only; the inputs a call consumes are put back outside the timing). The
outputs of the 1- and 2-thread calls are checked for the same bits first. ``grow_masses`` makes
274 of the 162,000 nodes with springs heavier at each call (the masses are put back before
each), spread over every block, so its serial sum visits every block: more than a step of a run,
whose few heavier nodes lie in a few blocks.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numba
import numpy as np
from _common import report

#: Nodes of a particle of the 1,000-particle packing (215,701 / 1,000) and its surface nodes
#: (162,000 / 1,000); the slots per surface node at the end of that run (158,091 / 162,000).
NODES_PER_PART = 216
SURFACE_PER_PART = 162
SLOTS_PER_SURFACE_NODE = 0.98
#: Share of the slots that act (g < 0) in a dense packing (the rest only carry rows).
ACTING_SHARE = 0.3
#: A slot's part is one of this many parts on either side in the numbering.
NEIGHBOUR_PARTS = 12


def synthetic(parts: int, seed: int = 1) -> dict:
    """The arrays of the passes at the sizes of the module docstring."""
    from mpfem.contact import _kernels as CK
    from mpfem.contact.penalty import part_members

    rng = np.random.default_rng(seed)
    n = parts * NODES_PER_PART
    surf = (np.arange(parts)[:, None] * NODES_PER_PART + np.arange(SURFACE_PER_PART)[None, :]).ravel()
    slaves = surf.astype(np.int64)
    slave_part = np.repeat(np.arange(parts), SURFACE_PER_PART).astype(np.int64)
    s = slaves.size
    facets = 2 * SURFACE_PER_PART - 4  # a closed triangulated surface
    local = rng.integers(0, SURFACE_PER_PART, size=(parts, facets, 3))
    tri_local = (local + (np.arange(parts) * SURFACE_PER_PART)[:, None, None]).reshape(-1, 3).astype(np.int64)
    tris = slaves[tri_local]
    per = rng.poisson(SLOTS_PER_SURFACE_NODE, size=s).clip(0, 3)
    slot_ptr = np.zeros(s + 1, dtype=np.int64)
    np.cumsum(per, out=slot_ptr[1:])
    owner = np.repeat(np.arange(s), per)
    offset = rng.integers(1, NEIGHBOUR_PARTS + 1, size=owner.size) * rng.choice([-1, 1], size=owner.size)
    slot_part = ((slave_part[owner] + offset) % parts).astype(np.int64)
    # distinct, increasing parts within a slave's slots (the layout's rule)
    key = owner * parts + slot_part
    keep = np.ones(key.size, dtype=bool)
    order = np.lexsort((slot_part, owner))
    key, owner, slot_part = key[order], owner[order], slot_part[order]
    keep[1:] = key[1:] != key[:-1]
    owner, slot_part = owner[keep], slot_part[keep]
    slot_ptr = np.zeros(s + 1, dtype=np.int64)
    np.cumsum(np.bincount(owner, minlength=s), out=slot_ptr[1:])
    m = slot_part.size
    p_near = (slot_part * facets + rng.integers(0, facets, size=m)).astype(np.int64)
    p_tri = np.where(rng.random(m) < ACTING_SHARE, p_near, -1)
    w = rng.random((m, 3)) + 0.01
    lists = CK.part_slot_lists(slot_ptr, slot_part, slave_part, parts)
    x = rng.normal(size=(n, 3))
    k_row = np.zeros(n)
    k_row[slaves] = rng.random(s)
    return {"n": n, "slaves": slaves, "slave_part": slave_part, "tris": tris, "tri_local": tri_local,
            "tri_size": rng.random(tris.shape[0]) + 0.1, "lists": lists, "slot_part": slot_part, "p_near": p_near, "p_tri": p_tri,
            "p_w": w / w.sum(axis=1, keepdims=True), "p_f": rng.normal(size=(m, 3)), "p_g": rng.normal(size=m),
            "p_k": rng.random(m), "p_e": rng.random(m), "p_d": rng.random(m), "p_dw": rng.random(m),
            "force": rng.normal(size=(n, 3)), "row": np.zeros(s), "row_used": rng.random(s) * 4.0,
            "x": x, "x_ref": x[slaves] + rng.normal(scale=1e-3, size=(s, 3)),
            "members": part_members(slave_part, parts), "part_shift": np.zeros((parts, 3)),
            "part_spread": np.zeros(parts), "k_row": k_row, "mass0": rng.random(n) + 1.0, "v": rng.normal(size=(n, 3)),
            "row0": rng.random(n) * 0.1, "slots": m}


def passes(d: dict) -> dict:
    """name -> (reset, call): ``reset()`` (untimed) puts back the inputs a call consumes (the
    springs grow_masses clears, the masses it grew), ``call()`` (timed) runs the pass once and
    returns its outputs."""
    from mpfem.contact import _kernels as CK
    from mpfem.contact.penalty import MASTER_RECORD_COLUMNS, MASTER_RECORD_NODES
    from mpfem.solver.contact_mass import grow_masses, grow_scratch, no_rows

    force, row = d["force"].copy(), d["row"].copy()
    shift, spread = d["part_shift"].copy(), d["part_spread"].copy()
    k_row, k_wall, mass, v = d["k_row"].copy(), np.zeros(d["n"]), d["mass0"].copy(), d["v"].copy()
    inv_mass = 1.0 / mass
    scratch = grow_scratch(d["n"])

    def reset_scatter():
        force[:] = d["force"]

    n_parts = d["members"][0].size - 1
    slot_part = d["slot_part"]
    part_master_ptr, master_pos = CK.master_order(slot_part, n_parts)
    m_node = np.empty((slot_part.size, MASTER_RECORD_NODES), dtype=np.int32)
    m_val = np.empty((slot_part.size, MASTER_RECORD_COLUMNS))
    CK.master_records(master_pos, d["tris"], d["p_near"], d["p_tri"], d["p_k"], d["p_w"], d["p_f"], m_node, m_val)
    node_slave = np.full(d["n"], -1, dtype=np.int32)
    node_slave[d["slaves"]] = np.arange(d["slaves"].size, dtype=np.int32)

    def scatter():
        out = CK.scatter(d["slaves"], node_slave, d["tri_size"], *d["members"], *d["lists"], part_master_ptr, m_node, m_val,
                         d["p_near"], d["p_tri"], d["p_f"], d["p_g"], d["p_k"], d["p_e"], d["p_d"], d["p_dw"], force, row,
                         d["row_used"])
        return out, force, row

    def part_motion():
        CK.part_motion(*d["members"], d["slaves"], d["x"], d["x_ref"], shift, spread)
        return shift, spread

    def max_displacement2():
        return CK.max_displacement2(d["slaves"], d["x"], d["x_ref"])

    def reset_grow():
        k_row[:] = d["k_row"]
        mass[:] = d["mass0"]
        inv_mass[:] = 1.0 / mass
        v[:] = d["v"]

    def grow():
        out = grow_masses(k_row, k_wall, *no_rows(), d["row0"], d["mass0"], mass, inv_mass, v, d["force"], 1e-7, 1.0, 1.0, *scratch)
        return out, mass, v

    def nothing():
        pass

    return {"scatter": (reset_scatter, scatter), "part_motion": (nothing, part_motion),
            "max_displacement2": (nothing, max_displacement2), "grow_masses": (reset_grow, grow)}


def _bits(value) -> bytes:
    if isinstance(value, tuple):
        return b"".join(_bits(v) for v in value)
    return np.asarray(value).tobytes()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if numba.config.NUMBA_NUM_THREADS < 2:
        raise SystemExit("run with NUMBA_NUM_THREADS=2 (numba caps set_num_threads at the start's count)")
    d = synthetic(args.parts)
    out = {"parts": args.parts, "nodes": d["n"], "surface_nodes": int(d["slaves"].size), "slots": int(d["slots"]),
           "rounds": args.rounds, "passes": {}}
    for name, (reset, fn) in passes(d).items():
        results = {}
        for threads in (1, 2):
            numba.set_num_threads(threads)
            reset()
            results[threads] = _bits(fn())  # compiled and warm
        assert results[1] == results[2], f"{name}: 1 and 2 threads differ"
        times = {1: [], 2: []}
        for _ in range(args.rounds):
            for threads in (1, 2):
                numba.set_num_threads(threads)
                reset()
                t0 = time.perf_counter()
                fn()
                times[threads].append(time.perf_counter() - t0)
        row = {}
        for threads in (1, 2):
            row[f"us_{threads}_thread_fastest"] = 1e6 * min(times[threads])
            row[f"us_{threads}_thread_median"] = 1e6 * statistics.median(times[threads])
        row["speed_up_fastest"] = min(times[1]) / min(times[2])
        out["passes"][name] = row
    report("contact_passes", out, args.json)


if __name__ == "__main__":
    main()
