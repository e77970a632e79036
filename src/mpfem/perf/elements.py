"""Element-kernel benchmark: ns per element per step ("time per zone cycle").

One structured box of Kuhn tets (``mesh.primitives.box``), one material, no walls and no
contact. The body starts with an affine, volume-preserving velocity field
v = rate diag(-1, 1/2, 1/2) (X - centre), so J2 elements yield during the warm-up and the timed
steps mix plastic loading, elastic unloading and wave reflections from the free faces. A timed
step is the bare element update the solver does every increment::

    InternalForce.apply   (element passes of the formulation, each block of elements ending with
                          the scan of its increments, + node-parallel CSR gather)
    combined_bound        (stable increment of the next step: the element bound of the blocks)
    kick_drift            (central-difference velocity and position update)

so node gather and update are included. The solver's global increment estimate
(``solver.increment``, Lanczos) is not: it belongs to the whole step. (Until 2026-12-15 the bare
step ran it too: a timed block starts from a copy of the warmed-up state, whose element bound has
moved more than the estimator's 5 %, so every block paid one Lanczos estimate, 17 ns per
element-step on a 40-step block of a gmsh cube and ~4x that on the 10-step blocks of
``benchmarks/bench_gmsh.py``; on the box, whose bound moves less, under 1 ns.) Nothing here asserts a time: the figures are printed
and written as JSON by the runner (``mpfem bench``) and by ``benchmarks/bench_elements.py``.
"""

from __future__ import annotations

import math
import os
import statistics
import time

import numpy as np

#: MCC granule properties (thesis Table 6-1), MPa, t/mm^3; J2 hardening rows (eqps, MPa).
E_MCC, NU_MCC, RHO_MCC = 1500.0, 0.35, 1.48e-9
HARDENING_MCC = ((0.0, 45.0), (0.2, 60.0), (1.0, 100.0))
#: Engineering strain imposed per step by the initial velocity field (dimensionless): yield
#: (sigma_y / E = 0.03) is reached after about 10 steps of the warm-up.
STRAIN_PER_STEP = 3.0e-3
#: Edge length of the benchmark box (mm); the element size follows from the element count.
BOX_EDGE = 1.0

KINDS = {
    "elastic_tet4": ("elastic", "tet4"),
    "elastic_tet4_anp": ("elastic", "tet4-anp"),
    "j2_tet4": ("j2", "tet4"),
    "j2_tet4_anp": ("j2", "tet4-anp"),
}


def box_divisions(n_tets: int) -> tuple[int, int, int]:
    """Divisions (nx, ny, nz) of a box with at least ``n_tets`` tets (6 per cube), nearly cubic."""
    cubes = max(1, math.ceil(n_tets / 6))
    n = max(1, round(cubes ** (1.0 / 3.0)))
    nz = max(1, math.ceil(cubes / (n * n)))
    return n, n, nz


def material(model: str):
    from mpfem.material.base import J2, Elastic

    if model == "j2":
        return J2(E_MCC, NU_MCC, RHO_MCC, hardening=HARDENING_MCC, name="mcc")
    return Elastic(E_MCC, NU_MCC, RHO_MCC, name="mcc")


def build_box_model(kind: str, n_tets: int, bulk_viscosity=(0.06, 1.2)):
    """(model, dt) for benchmark ``kind`` (a key of ``KINDS``) on at least ``n_tets`` tets."""
    from mpfem.mesh.primitives import box
    from mpfem.solver.model import PartInput, build_model

    model_name, element = KINDS[kind]
    nx, ny, nz = box_divisions(n_tets)
    h = BOX_EDGE / nx
    mesh = box((BOX_EDGE, BOX_EDGE, h * nz), (nx, ny, nz))
    model = build_model([PartInput("box", mesh, material(model_name), element)], bulk_viscosity=bulk_viscosity)
    dt = 0.9 * float(model.element_stable_increments().min())
    centre = 0.5 * (model.geometry.X.max(axis=0) + model.geometry.X.min(axis=0))
    rate = STRAIN_PER_STEP / dt
    model.initial_velocity[:] = (model.geometry.X - centre) * (rate * np.array([-1.0, 0.5, 0.5]))
    return model, dt


#: gmsh puts about this many tets in a unit volume meshed at size h, times 1 / h^3 (measured
#: on the unit cube: 6.9 at h = 0.02-0.05); used to pick h for a requested count.
GMSH_TETS_PER_CUBED_SIZE = 6.9


def gmsh_cube(n_tets: int):
    """A unit cube (``BOX_EDGE``) meshed by gmsh (Delaunay, optimised) with about ``n_tets``
    tets, in gmsh's own node and element numbering."""
    import gmsh

    from mpfem.mesh.core import TetMesh, oriented
    from mpfem.mesh.primitives import gmsh_session, gmsh_tetrahedra

    h = BOX_EDGE * (GMSH_TETS_PER_CUBED_SIZE / max(n_tets, 48)) ** (1.0 / 3.0)
    with gmsh_session("bench_cube"):
        gmsh.model.occ.addBox(0.0, 0.0, 0.0, BOX_EDGE, BOX_EDGE, BOX_EDGE)
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMin", h)
        gmsh.option.setNumber("Mesh.MeshSizeMax", h)
        gmsh.option.setNumber("Mesh.Algorithm3D", 1)
        gmsh.option.setNumber("Mesh.Optimize", 1)
        gmsh.option.setNumber("General.NumThreads", 1)
        points, tets = gmsh_tetrahedra()
    return TetMesh(points, oriented(points, tets)).checked("gmsh cube")


def build_mesh_model(kind: str, mesh, renumber: bool = True, bulk_viscosity=(0.06, 1.2)):
    """(model, dt) for benchmark ``kind`` on ``mesh`` (e.g. ``gmsh_cube``), renumbered by
    build_model (``renumber``, scene solver.renumber) or as given; the same initial velocity field as the box."""
    from mpfem.solver.model import PartInput, build_model

    model_name, element = KINDS[kind]
    model = build_model([PartInput("cube", mesh, material(model_name), element)], bulk_viscosity=bulk_viscosity,
                        renumber=renumber)
    dt = 0.9 * float(model.element_stable_increments().min())
    centre = 0.5 * (model.geometry.X.max(axis=0) + model.geometry.X.min(axis=0))
    rate = STRAIN_PER_STEP / dt
    model.initial_velocity[:] = (model.geometry.X - centre) * (rate * np.array([-1.0, 0.5, 0.5]))
    return model, dt


def bare_steps(model, state, dt: float, steps: int) -> None:
    """``steps`` bare element steps (see the module docstring) on ``state``."""
    from mpfem.solver import _kernels as solver_kernels
    from mpfem.solver.terms import InternalForce

    internal = InternalForce(global_estimate=False)  # the element bound alone (module docstring)
    for _ in range(steps):
        solver_kernels.kick_drift(state.force, model.masses.inv_mass, state.v, state.x, dt, dt)
        state.dt = dt
        state.t += dt
        state.step += 1
        internal.apply(model, state)
        internal.stable_dt(state)


def plastic_fraction(state) -> float:
    sv = [s for s in state.statevars if s is not None]
    if not sv:
        return 0.0
    return float(np.mean(np.concatenate([s[:, 6] for s in sv]) > 0.0))


def element_benchmark(kind: str, n_tets: int, threads: int, steps: int = 20, repeats: int = 5,
                      warmup: int = 40, model_dt=None) -> dict:
    """Median ns per element-step of ``kind`` over ``repeats`` timed blocks of ``steps`` steps.

    Each repetition restarts from the same warmed-up state copy, so every block times the same
    work. Returns a dict with the median, min, max and all samples (wall clock), the median
    process CPU time per element-step (all threads summed: on one thread it is the figure that
    does not grow with the neighbours' load), and the load average.
    """
    import numba

    from mpfem.solver.model import new_state
    from mpfem.solver.terms import InternalForce

    previous = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        model, dt = model_dt if model_dt is not None else build_box_model(kind, n_tets)
        state = new_state(model)
        state.dt = dt
        InternalForce().apply(model, state)
        bare_steps(model, state, dt, warmup)
        samples, cpu = [], []
        for _ in range(repeats):
            s = _copy_state(state)
            t0 = time.perf_counter()
            c0 = time.process_time()
            bare_steps(model, s, dt, steps)
            cpu.append(1e9 * (time.process_time() - c0) / (steps * model.n_elements))
            samples.append(1e9 * (time.perf_counter() - t0) / (steps * model.n_elements))
        ok = bool(np.all(state.elem_dt > 0))
    finally:
        numba.set_num_threads(previous)
    return {
        "kind": kind,
        "elements": model.n_elements,
        "nodes": model.n_nodes,
        "threads": threads,
        "steps": steps,
        "repeats": repeats,
        "ns_per_element_step": statistics.median(samples),
        "ns_min": min(samples),
        "ns_max": max(samples),
        "samples": samples,
        "cpu_ns_per_element_step": statistics.median(cpu),
        "cpu_samples": cpu,
        "plastic_fraction": plastic_fraction(s),
        "valid": ok,
        "threading_layer": _threading_layer(),
        "loadavg": list(os.getloadavg()),
    }


def _threading_layer() -> str | None:
    import numba

    try:
        return numba.threading_layer()
    except ValueError:  # no parallel region has run yet
        return None


def _copy_state(state):
    import copy

    s = copy.copy(state)
    for name in ("x", "v", "fint", "force", "fe", "elem_dt", "w_int", "w_visc", "vol_cur", "pressure",
                 "estimate", "ritz"):
        setattr(s, name, getattr(state, name).copy())
    s.statevars = [None if a is None else a.copy() for a in state.statevars]
    return s
