"""Element kernels: ns per element per step (time per zone cycle), node gather and update included.

    python benchmarks/bench_elements.py [--tets 300000] [--threads 1 2] [--steps 20] [--repeats 7]
                                        [--kinds elastic_tet4 j2_tet4 j2_tet4_anp] [--json]
    python benchmarks/bench_elements.py --ab REV [--mesh gmsh|box] [--tets 120000] [--threads 1 2]
                                        [--rounds 9] [--json]
    python benchmarks/bench_elements.py --passes [--mesh gmsh|box] [--tets 120000] [--rounds 7] [--json]

Reports the median over repetitions (wall clock), min and max, the median process CPU time
(one thread: independent of the machine's other load), the plastic fraction, the load average.
Target: J2 tet4-anp <= 100 ns on one thread; 2 threads >= 1.7x faster.

``--ab REV``: the J2 tet4-anp element forces (element volumes, nodal pressures, J2 update and
forces, node gather: ``InternalForce.apply``) of this checkout against the element kernels of git
revision ``REV`` (before the int32 tables: ``solver/_kernels.py`` and ``material/_kernels.py`` of
REV, loaded from git into a temporary folder and called as REV called them, on int64 copies of the
index tables and with the hardening table's final slope), in one process, interleaved
(``--rounds`` rounds of ``AB_CALLS`` calls each, alternating which goes first; medians of CPU
and wall time per element-call). Both start every round from the same warmed-up state (the
bare-step warm-up of ``perf.elements``, the yielding velocity field), and the forces, nodal
sums, state variables, increments and energies of the two are checked for the same bits every
round. ``--mesh gmsh`` (the default) is ``perf.elements.gmsh_cube`` renumbered by build_model, as
in ``bench_gmsh.py``.

``--passes``: where the J2 tet4-anp bare step's time goes, one thread: each pass of it timed
alone on the same warmed-up state (element volumes, nodal pressures, J2 update and forces, node
gather, minimum increment, kick-drift with a zero increment), ``AB_CALLS`` calls per round,
medians over ``--rounds`` rounds of CPU ns per element, beside the whole bare step. The J2 pass
restores its state variables before every call (the copy is timed as ``state_copy``: subtract
it).
"""

from __future__ import annotations

import argparse
import importlib
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import report

#: Element-force calls per timed block of ``--ab``.
AB_CALLS = 10
#: Warm-up steps of ``--ab`` before the first round (perf.elements' bare steps: the elements yield).
AB_WARMUP = 40
#: The revision files ``--ab`` loads, and the module name each gets in the temporary folder.
AB_FILES = {"src/mpfem/material/_kernels.py": "material_kernels", "src/mpfem/solver/_kernels.py": "solver_kernels"}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tets", type=int, default=None, help="default 300000 (120000 with --ab)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--kinds", nargs="+", default=["elastic_tet4", "j2_tet4", "j2_tet4_anp"])
    ap.add_argument("--ab", metavar="REV", help="A/B against the element kernels of git revision REV")
    ap.add_argument("--passes", action="store_true", help="time each pass of the bare step alone")
    ap.add_argument("--mesh", choices=("gmsh", "box"), default="gmsh", help="--ab / --passes mesh")
    ap.add_argument("--rounds", type=int, default=9, help="--ab rounds")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.ab:
        report("elements_ab", ab(args.ab, args.mesh, args.tets or 120_000, args.threads, args.rounds), args.json)
        return
    if args.passes:
        report("elements_passes", passes(args.mesh, args.tets or 120_000, args.rounds), args.json)
        return

    from mpfem.perf.elements import build_box_model, element_benchmark

    tets = args.tets or 300_000
    out = {}
    for kind in args.kinds:
        md = build_box_model(kind, tets)
        for t in args.threads:
            r = element_benchmark(kind, tets, t, steps=args.steps, repeats=args.repeats, model_dt=md)
            out[f"{kind}_{t}"] = r
    anp = [out.get(f"j2_tet4_anp_{t}") for t in (1, 2)]
    if all(anp):
        out["j2_anp_speedup_2_threads"] = anp[0]["ns_per_element_step"] / anp[1]["ns_per_element_step"]
        out["targets"] = {"j2_anp_1_thread_ns": 100.0, "j2_anp_1_thread_over_target": anp[0]["ns_per_element_step"] / 100.0,
                          "j2_anp_1_thread_cpu_over_target": anp[0]["cpu_ns_per_element_step"] / 100.0,
                          "speedup_2_threads": 1.7}
    report("elements", out, args.json)


def revision_kernels(rev: str):
    """The solver kernel module of git revision ``rev``, loaded from a temporary folder (its
    material kernels beside it, its import of them pointed there; numba caches it there)."""
    root = Path(__file__).resolve().parent.parent
    sha = subprocess.run(["git", "rev-parse", "--short", rev], cwd=root, check=True, capture_output=True,
                         text=True).stdout.strip()
    folder = Path(tempfile.gettempdir()) / f"mpfem_ab_{sha}"
    folder.mkdir(exist_ok=True)
    prefix = f"ab_{sha}_"
    for path, name in AB_FILES.items():
        text = subprocess.run(["git", "show", f"{sha}:{path}"], cwd=root, check=True, capture_output=True,
                              text=True).stdout
        text = text.replace("from mpfem.material._kernels import", f"from {prefix}material_kernels import")
        target = folder / f"{prefix}{name}.py"
        if not target.exists() or target.read_text() != text:
            target.write_text(text)
    sys.path.insert(0, str(folder))
    return importlib.import_module(f"{prefix}solver_kernels"), sha


def _j2_anp_model(mesh_kind: str, n_tets: int):
    """(model, dt) of the J2 tet4-anp benchmark on the gmsh cube (renumbered) or the box."""
    from mpfem.mesh.primitives import box
    from mpfem.perf.elements import BOX_EDGE, box_divisions, build_mesh_model, gmsh_cube

    if mesh_kind == "gmsh":
        mesh = gmsh_cube(n_tets)
    else:
        nx, ny, nz = box_divisions(n_tets)
        mesh = box((BOX_EDGE, BOX_EDGE, BOX_EDGE / nx * nz), (nx, ny, nz))
    return build_mesh_model("j2_tet4_anp", mesh)


def passes(mesh_kind: str, n_tets: int, rounds: int) -> dict:
    """The ``--passes`` profile (module docstring)."""
    import numba

    from mpfem.perf.elements import _copy_state, bare_steps
    from mpfem.solver import _kernels as kernels
    from mpfem.solver.model import new_state
    from mpfem.solver.terms import BOUND_BLOCK, InternalForce

    model, dt = _j2_anp_model(mesh_kind, n_tets)
    geo, tab, top, rho = model.geometry, model.tables, model.topology, model.masses.elem_rho
    (g,) = model.groups
    b1, b2 = model.bulk_viscosity
    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        state = new_state(model)
        state.dt = dt
        InternalForce().apply(model, state)
        bare_steps(model, state, dt, AB_WARMUP)
        s = state
        sv = s.statevars[0]
        sv_start = sv.copy()
        stepped = _copy_state(state)

        n_blocks = -(-model.n_elements // BOUND_BLOCK)
        bound_low, bound_at = np.empty(n_blocks), np.empty((n_blocks, 2), dtype=np.int64)

        def j2():
            sv[:] = sv_start
            kernels.j2_forces(g.elem_start, g.elem_stop, geo.tets, s.x, s.v, dt, geo.volume0, tab.elem_mat,
                              tab.mat_K, tab.mat_mu, tab.hard_eps, tab.hard_sig, tab.hard_slope, tab.hard_n, rho,
                              b1, b2, 1, s.pressure, sv, s.fe, s.elem_dt, s.w_visc, BOUND_BLOCK, bound_low, bound_at)

        fns = {
            "element_volumes": lambda: kernels.element_volumes(g.elem_start, g.elem_stop, geo.tets, s.x, s.vol_cur),
            "nodal_pressures": lambda: kernels.nodal_pressures(g.node_start, g.node_stop, top.node_ptr,
                                                               top.node_elems, s.vol_cur, top.node_volume0,
                                                               top.node_K, s.pressure),
            "j2_forces": j2,
            "state_copy": lambda: sv.__setitem__(slice(None), sv_start),
            "gather_internal": lambda: kernels.gather_internal(top.node_ptr, top.node_slots, s.fe, s.v, dt, s.fint,
                                                               s.force, s.w_int),
            "min_increment": lambda: kernels.min_increment(s.elem_dt),
            "kick_drift": lambda: kernels.kick_drift(s.force, model.masses.inv_mass, s.v, s.x, 0.0, 0.0),
            "bare_step": lambda: bare_steps(model, stepped, dt, 1),
        }
        samples = {k: [] for k in fns}
        for _ in range(rounds):
            for name, fn in fns.items():
                fn()
                c0 = time.process_time()
                for _ in range(AB_CALLS):
                    fn()
                samples[name].append(1e9 * (time.process_time() - c0) / (AB_CALLS * model.n_elements))
    finally:
        numba.set_num_threads(previous)
    out = {"mesh": mesh_kind, "elements": model.n_elements, "nodes": model.n_nodes}
    out["cpu_ns_per_element"] = {k: statistics.median(v) for k, v in samples.items()}
    out["loadavg"] = list(os.getloadavg())
    return out


def ab(rev: str, mesh_kind: str, n_tets: int, threads: list, rounds: int) -> dict:
    """The ``--ab`` comparison (module docstring)."""
    import numba

    from mpfem.perf.elements import _copy_state, bare_steps
    from mpfem.solver.model import new_state
    from mpfem.solver.terms import InternalForce

    before, sha = revision_kernels(rev)
    model, dt = _j2_anp_model(mesh_kind, n_tets)
    geo, tab, top, rho = model.geometry, model.tables, model.topology, model.masses.elem_rho
    (g,) = model.groups
    b1, b2 = model.bulk_viscosity
    wide = {name: np.ascontiguousarray(a, dtype=np.int64) for name, a in
            (("tets", geo.tets), ("ptr", top.node_ptr), ("elems", top.node_elems), ("local", top.node_slots % 4),
             ("mat", tab.elem_mat), ("n", tab.hard_n))}
    final_slope = tab.hard_slope[np.arange(tab.hard_n.size), tab.hard_n - 1].copy()

    def forces_before(s):
        before.element_volumes(g.elem_start, g.elem_stop, wide["tets"], s.x, s.vol_cur)
        before.nodal_pressures(g.node_start, g.node_stop, wide["ptr"], wide["elems"], s.vol_cur, top.node_volume0,
                               top.node_K, s.pressure)
        before.j2_forces(g.elem_start, g.elem_stop, wide["tets"], s.x, s.v, s.dt, geo.volume0, wide["mat"], tab.mat_K,
                         tab.mat_mu, tab.hard_eps, tab.hard_sig, wide["n"], final_slope, rho, b1, b2, 1, s.pressure,
                         s.statevars[0], s.fe, s.elem_dt, s.w_visc)
        before.gather_internal(wide["ptr"], wide["elems"], wide["local"], s.fe, s.v, s.dt, s.fint, s.force, s.w_int)

    internal = InternalForce(global_estimate=False)

    def forces_after(s):
        internal.apply(model, s)

    state = new_state(model)
    state.dt = dt
    internal.apply(model, state)
    previous = numba.get_num_threads()
    out = {"revision": sha, "mesh": mesh_kind, "elements": model.n_elements, "nodes": model.n_nodes,
           "calls_per_round": AB_CALLS, "rounds": rounds}
    try:
        bare_steps(model, state, dt, AB_WARMUP)
        for t in threads:
            numba.set_num_threads(min(t, numba.config.NUMBA_NUM_THREADS))
            samples = {"before": ([], []), "after": ([], [])}
            fns = {"before": forces_before, "after": forces_after}
            same = True
            for r in range(rounds):
                ends = {}
                for name in (("before", "after") if r % 2 == 0 else ("after", "before")):
                    s = _copy_state(state)
                    fns[name](s)  # the first call after the copy refills the caches: not timed
                    t0, c0 = time.perf_counter(), time.process_time()
                    for _ in range(AB_CALLS):
                        fns[name](s)
                    per = 1e9 / (AB_CALLS * model.n_elements)
                    samples[name][0].append(per * (time.process_time() - c0))
                    samples[name][1].append(per * (time.perf_counter() - t0))
                    ends[name] = s
                a, b = ends["before"], ends["after"]
                same = same and all(np.array_equal(getattr(a, k), getattr(b, k)) for k in
                                    ("fe", "elem_dt", "w_visc", "fint", "force", "w_int", "pressure", "vol_cur"))
                same = same and np.array_equal(a.statevars[0], b.statevars[0])
            row = {}
            for name, (cpu, wall) in samples.items():
                row[f"{name}_cpu_ns"] = statistics.median(cpu)
                row[f"{name}_wall_ns"] = statistics.median(wall)
                row[f"{name}_cpu_samples"] = cpu
            row["after_over_before_cpu"] = row["after_cpu_ns"] / row["before_cpu_ns"]
            row["after_over_before_wall"] = row["after_wall_ns"] / row["before_wall_ns"]
            row["same_bits"] = bool(same)
            out[f"{t}_thread"] = row
    finally:
        numba.set_num_threads(previous)
    out["loadavg"] = list(os.getloadavg())
    return out


if __name__ == "__main__":
    main()
