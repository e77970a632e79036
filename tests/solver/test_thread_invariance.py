"""Thread-count invariance (issue 15): a compaction with walls and particle contact, and one on
the periodic cell, give the same bits on 1 and on 2 numba threads (the reference of each is the
run on the other thread count).

Every parallel kernel writes each output from one loop index only (element forces per element,
the gather per node, contact per slave, the broad phase per slave and per triangle) and every
sum across the model is serial, so the thread count must not change a single bit: equality is
exact, no tolerance. Numba's ``prange`` reductions would break this (each thread sums its own
chunk, then the partial sums are added), which is what the test is there to catch.

The runs go in a child process with ``NUMBA_NUM_THREADS=2``: numba caps ``set_num_threads`` at
the thread count the process started with, and the suite may run with one.
"""

import json
import os
import subprocess
import sys

import numpy as np

#: Closed-die strain of the wall-cell run (8 spheres of radius 0.49 at spacing 1: the axial gaps,
#: 0.01 to each wall and 0.02 between the layers, close at a strain of 0.020, so the second half
#: presses particle on particle and on the walls). Short: on a busy machine every parallel
#: launch of the 2-thread run can wait a time slice.
WALL_STRAIN = 0.04
#: Strain of the periodic run (2 bcc spheres of radius 0.432, 0.866 apart: in contact with each
#: other's images from the first steps).
PERIODIC_STRAIN = 0.04
#: Summary keys that are timings or otherwise not results.
NOT_RESULTS = ("wall_s", "solver_wall_s", "elapsed_s", "wall_time_s")


def _flatten(prefix, value, out):
    """Arrays and numbers of a nested dict/list, keyed by path."""
    if isinstance(value, dict):
        for k, v in value.items():
            if k not in NOT_RESULTS:
                _flatten(f"{prefix}/{k}", v, out)
    elif isinstance(value, (list, tuple)) and value and isinstance(value[0], (dict, list, tuple)):
        for i, v in enumerate(value):
            _flatten(f"{prefix}[{i}]", v, out)
    else:
        out[prefix] = value


def _same_bits(a, b) -> bool:
    """The same type, shape and bytes (NaN equal to itself, -0.0 not equal to 0.0)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype.kind in "OUS" or b.dtype.kind in "OUS":
        return a.dtype == b.dtype and a.shape == b.shape and bool(np.all(a == b))
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def runs_on_one_and_two_threads() -> dict:
    """The two compactions on 1 and on 2 threads; returns per case the keys that differ, how many
    values were compared, and the thread counts the step loop ran on."""
    import numba

    from mpfem.compaction.cell import CompactionSpec, CompactionTest
    from mpfem.mesh.lattice import lattice_packing
    from mpfem.solver.simulation import Simulation

    seen: list = []
    forces = Simulation._forces

    def counted(self, state):
        if state.step == 1:
            seen.append(numba.get_num_threads())
        forces(self, state)

    Simulation._forces = counted
    cases = {
        "walls": (lattice_packing("sc", 2, 0.49, 1.0, 0.2),
                  dict(path="closed-die", to_strain=WALL_STRAIN, friction=0.2, history_every=20)),
        "periodic": (lattice_packing("bcc", 1, 0.432, 1.0, 0.2),
                     dict(cell="periodic", to_strain=PERIODIC_STRAIN, friction=0.2, history_every=20)),
    }
    out = {}
    for name, (packing, kw) in cases.items():
        flat = []
        seen.clear()
        for threads in (1, 2):
            r = CompactionTest(CompactionSpec(threads=threads, **kw), packing=packing).run()
            values: dict = {}
            _flatten("summary", r.summary, values)
            _flatten("macro", r.macro, values)
            _flatten("history", r.result.history, values)
            _flatten("solver_summary", r.result.summary, values)
            values["state/x"] = r.result.state.x
            values["state/v"] = r.result.state.v
            flat.append(values)
        a, b = flat
        differ = sorted(k for k in a.keys() | b.keys() if k not in a or k not in b or not _same_bits(a[k], b[k]))
        out[name] = {"differ": differ, "compared": len(a), "threads": list(seen),
                     "steps": int(a["solver_summary/steps"]),
                     "pairs": int(np.max(a["history/terms/contact/active_pairs"]))}
    Simulation._forces = forces
    return out


def test_compactions_give_the_same_bits_on_one_and_two_threads():
    """Histories, macroscopic curves, summaries and the final state of a closed die with walls
    and contact, and of a periodic cell, are bit-identical on 1 and 2 threads."""
    code = ("import json\n"
            "from tests.solver.test_thread_invariance import runs_on_one_and_two_threads as run\n"
            "print(json.dumps(run()))\n")
    env = dict(os.environ, NUMBA_NUM_THREADS="2")
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600, cwd=root)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    for name, case in out.items():
        assert case["threads"] == [1, 2], (name, case["threads"])  # the second run really ran on 2 threads
        assert case["pairs"] > 0, name  # particle contact took part
        assert case["compared"] > 50, name
        assert case["differ"] == [], (name, case["differ"])


def test_min_quality_kernel_has_the_bits_of_the_numpy_expression():
    """The summary's ``min_element_quality`` from the element-parallel kernel equals the numpy
    expression it replaced bit for bit, per element (6 sqrt(2) V and L_rms) and in the minimum,
    on a gmsh ball and a box moved by random displacements of 10 % of the edge (0 bits: the
    same operations in the same order)."""
    import math

    from mpfem.material import Elastic
    from mpfem.mesh.primitives import box, sphere
    from mpfem.solver import _kernels
    from mpfem.solver.model import PartInput, build_model, new_state
    from mpfem.solver.simulation import _min_quality, _min_quality_numpy

    rng = np.random.default_rng(7)
    mat = Elastic(E=1000.0, nu=0.3, density=1e-9)
    for mesh in (sphere(0.5, 0.12), box([1.0, 1.0, 1.0], [5, 5, 5])):
        model = build_model([PartInput("p", mesh, mat)])
        state = new_state(model)
        state.x[:] += 0.02 * rng.standard_normal(state.x.shape)
        assert _min_quality(model, state) == _min_quality_numpy(model, state)
        m = model.n_elements
        v, l_rms = np.empty(m), np.empty(m)
        _kernels.quality_parts(model.geometry.tets, state.x, 6.0 * math.sqrt(2.0), v, l_rms)
        p = state.x[model.geometry.tets]
        d = p[:, [1, 2, 3, 2, 3, 3]] - p[:, [0, 0, 0, 1, 1, 2]]
        vol = np.einsum("ij,ij->i", p[:, 1] - p[:, 0], np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0])) / 6.0
        assert np.array_equal(v, 6.0 * math.sqrt(2.0) * vol)
        assert np.array_equal(l_rms, np.sqrt(np.mean(np.einsum("ijk,ijk->ij", d, d), axis=1)))


def test_element_bound_of_the_blocks_is_the_serial_scan():
    """``combined_bound`` over blocks (each block scanned on its own, as the element kernels do
    at the end of each block) returns the serial ``min_increment``'s (increment, element, first
    invalid element) exactly: ties (the first element of the smallest wins), an invalid element
    (negative, zero, NaN, inf; the first one wins) in any block, block sizes that do and do not
    divide the count."""
    from mpfem.solver import _kernels

    rng = np.random.default_rng(3)
    for m in (1, 5, 256, 10_000, 50_001):
        base = rng.uniform(1e-8, 2e-8, m)
        base[rng.integers(0, m, 3)] = 1e-8  # ties at the minimum
        cases = [base]
        for bad in (-1e-9, 0.0, np.nan, np.inf):
            c = base.copy()
            c[rng.integers(0, m, 2)] = bad
            cases.append(c)
        for c in cases:
            for block in (1, 7, 256, 4096):
                n = -(-m // block)
                low, at = np.empty(n), np.empty((n, 2), dtype=np.int64)
                for b in range(n):
                    lo = b * block
                    d, w, bad = _kernels.min_increment(c[lo:lo + block])
                    low[b], at[b] = (np.inf, (lo + w, lo + bad)) if bad >= 0 else (d, (lo + w, -1))
                got, want = _kernels.combined_bound(c, low, at), _kernels.min_increment(c)
                assert got[1:] == want[1:] and (got[0] == want[0] or (np.isnan(got[0]) and np.isnan(want[0])))


def test_element_kernels_bound_is_the_serial_scan_of_their_increments():
    """The element bound the force kernels find block by block (``InternalForce.stable_dt``) is
    the serial scan of the increments they wrote (``block_bound=False``), on a model of two
    element groups (an elastic and a J2 part) before and after an element is inverted."""
    from mpfem.material import J2, Elastic
    from mpfem.mesh.primitives import box
    from mpfem.solver.model import PartInput, build_model, new_state
    from mpfem.solver.terms import BOUND_BLOCK, InternalForce

    model = build_model([PartInput("a", box((1.0, 1.0, 1.0), (8, 8, 8)), Elastic(E=200e3, nu=0.3, density=7.8e-9)),
                         PartInput("b", box((1.0, 1.0, 1.0), (8, 8, 8), origin=(2.0, 0.0, 0.0)), J2(E=200e3, nu=0.3, density=7.8e-9, hardening=[(0.0, 250.0)]))],
                        bulk_viscosity=(0.06, 1.2))
    assert len(model.groups) == 2 and model.n_elements > 2 * BOUND_BLOCK
    rng = np.random.default_rng(5)
    state = new_state(model)
    state.dt = 1e-8
    state.x += 1e-3 * rng.standard_normal(state.x.shape)
    blocks, serial = InternalForce(global_estimate=False), InternalForce(global_estimate=False, block_bound=False)
    for inverted in (None, model.n_elements - 3, 5):
        if inverted is not None:
            a, b = model.geometry.tets[inverted, :2]
            state.x[[a, b]] = state.x[[b, a]]  # swap two corners: J < 0
        blocks.apply(model, state)
        serial.apply(model, state)
        assert blocks.stable_dt(state) == serial.stable_dt(state)
        assert (serial.stable_dt(state)[2] >= 0) == (inverted is not None)


def _threads_in_worker():
    import numba

    return numba.get_num_threads()


def test_pool_workers_share_out_the_threads():
    """Campaign and calibration workers (``worker_pool``: ``limit_threads`` as the pool's
    initializer) split NUMBA_NUM_THREADS between them: 2 workers of a 2-thread process run 1
    thread each, 1 worker keeps both (checked in a worker of the pool the two use)."""
    import numba

    from mpfem.solver.threads import worker_pool, worker_threads

    total = numba.config.NUMBA_NUM_THREADS
    assert worker_threads(1) == total
    assert worker_threads(2) == max(1, total // 2)
    assert worker_threads(10 * total) == 1
    with worker_pool(2) as pool:
        assert pool.submit(_threads_in_worker).result() == max(1, total // 2)
