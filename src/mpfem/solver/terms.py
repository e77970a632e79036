"""The force terms a scene is made of, and the internal-force term every scene has.

A term has::

    name: str
    bind(model)                   allocate its buffers once, before the first step
    stable_dt(model) -> float     the largest increment this term alone allows (math.inf: none)
    penalty_springs(model)        optional: (nodes, k) of its penalty springs (N/mm, with any
                                  Gershgorin factor); the solver sums them over the terms per node
    apply(model, state)           add its nodal forces (N) to state.force at state.x, state.t;
                                  state.v holds v(t - dt/2) and state.dt the increment just made
    energies() -> dict            cumulative energies (mJ) it contributes, keys among
                                  ALLWK (work done on the body), ALLCE (stored penalty energy),
                                  ALLFD (friction dissipation)
    record() -> dict              quantities for the history at this instant (may be empty)
    summary() -> dict             figures for the run summary (may be empty)

The solver sums the energies of all terms into ETOTAL = ALLKE + ALLIE + ALLVD + ALLFD + ALLCE
- ALLWK, which stays constant (= the initial kinetic energy) in an exact integration.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from mpfem.solver import _kernels as kernels
from mpfem.solver.increment import stable_increment
from mpfem.solver.model import Model, State

#: Elements per block of the element bound: each block of the element kernels' prange ends by
#: scanning its own increments while they are in the cache (``_kernels._block_bound``), and
#: ``_kernels.combined_bound`` combines the blocks. Small enough that the blocks split evenly
#: over two threads on the smallest compaction models (74 blocks at 18,771 elements); the result
#: is the serial scan's for any block size.
BOUND_BLOCK = 256


class Term(Protocol):
    name: str
    #: "wall" files the term's record under history["walls"], anything else under history["terms"]
    kind: str

    def bind(self, model: Model) -> None: ...

    def stable_dt(self, model: Model) -> float: ...

    def apply(self, model: Model, state: State) -> None: ...

    def energies(self) -> dict[str, float]: ...

    def record(self) -> dict: ...

    def summary(self) -> dict: ...

    # checkpoints (mpfem.io.checkpoint): the state carried between steps, as arrays and numbers
    def checkpoint_state(self) -> dict: ...

    def restore_state(self, saved: dict) -> None: ...


class InternalForce:
    """Element stresses and internal forces of every element group, then the node gather.

    ``global_estimate``: the stable increment is the global estimate of solver/increment.py
    guarded by the element bound (default); False gives the element bound alone.
    """

    name = "internal"

    def __init__(self, global_estimate: bool = True, block_bound: bool = True):
        self.global_estimate = global_estimate
        #: False: the element bound is the serial scan of state.elem_dt (the reference path)
        self.block_bound = block_bound
        self._model: Model | None = None
        self._bound_low = np.zeros(0)  # (blocks,) smallest increment of each block, s
        self._bound_at = np.zeros((0, 2), dtype=np.int64)  # (blocks, 2) its element, first bad element
        self._group_blocks: list[tuple[int, int]] = []  # each group's slice of the blocks
        self._bound_of: tuple | None = None  # (state.elem_dt, step) the blocks were found on

    def apply(self, model: Model, state: State) -> None:
        if self._model is not model:
            self._bind_blocks(model)
        b1, b2 = model.bulk_viscosity
        dt = state.dt
        geo, tab, top, rho = model.geometry, model.tables, model.topology, model.masses.elem_rho
        for g, sv, (b0, b_end) in zip(model.groups, state.statevars, self._group_blocks):
            p_source = _nodal_pressure_source(model, state, g)
            low, at = self._bound_low[b0:b_end], self._bound_at[b0:b_end]
            if g.model == "j2":
                kernels.j2_forces(g.elem_start, g.elem_stop, geo.tets, state.x, state.v, dt, geo.volume0,
                                  tab.elem_mat, tab.mat_K, tab.mat_mu, tab.hard_eps, tab.hard_sig,
                                  tab.hard_slope, tab.hard_n, rho, b1, b2, p_source, state.pressure,
                                  sv, state.fe, state.elem_dt, state.w_visc, BOUND_BLOCK, low, at)
            else:
                kernels.elastic_forces(g.elem_start, g.elem_stop, geo.tets, state.x, state.v, dt, geo.volume0,
                                       geo.dref_inv, tab.elem_mat, tab.mat_K, tab.mat_mu, rho,
                                       b1, b2, p_source, state.pressure, state.fe, state.elem_dt, state.w_visc,
                                       BOUND_BLOCK, low, at)
        kernels.gather_internal(top.node_ptr, top.node_slots, state.fe, state.v, dt,
                                state.fint, state.force, state.w_int)
        self._bound_of = (state.elem_dt, state.step)

    def _bind_blocks(self, model: Model) -> None:
        """The blocks of BOUND_BLOCK elements of each group (groups in element order)."""
        self._model = model
        self._group_blocks = []
        n = 0
        for g in model.groups:
            k = -(-(g.elem_stop - g.elem_start) // BOUND_BLOCK)
            self._group_blocks.append((n, n + k))
            n += k
        self._bound_low = np.full(n, np.inf)
        self._bound_at = np.full((n, 2), -1, dtype=np.int64)
        self._bound_of = None

    def stable_dt(self, state: State) -> tuple[float, int, int]:
        """(stable increment s, the element of the smallest element bound, first invalid element
        or -1) at the positions of the last ``apply``. The increment is the global estimate of
        solver/increment.py, guarded by the element bound; with an invalid element, the bound.
        The element bound comes from the blocks the last ``apply`` found on this state and step;
        else (a state restored from a checkpoint, ``block_bound`` False) from the serial scan of
        state.elem_dt: the same three numbers."""
        of = self._bound_of
        if self.block_bound and of is not None and of[0] is state.elem_dt and of[1] == state.step:
            dt_el, e_min, bad = kernels.combined_bound(state.elem_dt, self._bound_low, self._bound_at)
        else:
            dt_el, e_min, bad = kernels.min_increment(state.elem_dt)
        if bad >= 0 or not self.global_estimate or self._model is None:
            return dt_el, e_min, bad
        return stable_increment(self._model, state, dt_el), e_min, bad

    def summary(self, state: State) -> dict:
        """Figures of the last global estimate: ``dt_estimator`` 2 / sqrt(lambda_max) of M^-1 K (s,
        before bulk viscosity), ``dt_element_bound`` the smallest element bound then (s),
        ``estimator_updates`` how many estimates the run made."""
        est = state.estimate
        if not self.global_estimate or est.size == 0 or est[3] == 0:
            return {}
        return {"dt_estimator": float(est[0]), "dt_element_bound": float(est[1]),
                "estimator_updates": int(est[3])}

    def element_stresses(self, model: Model, state: State) -> np.ndarray:
        """(m, 6) Cauchy stress of every element (xx, yy, zz, xy, yz, zx; MPa) at state.x, as the
        force kernels have it, without the bulk-viscosity part: J2 parts the stored Kirchhoff
        deviator over J, elastic parts the neo-Hookean deviator; plus the element's mean stress
        (element K ln J / J, or the mean nodal pressure of tet4-anp)."""
        out = np.zeros((model.n_elements, 6))
        geo, tab = model.geometry, model.tables
        for g, sv in zip(model.groups, state.statevars):
            p_source = _nodal_pressure_source(model, state, g)
            if g.model == "j2":
                kernels.j2_stresses(g.elem_start, g.elem_stop, geo.tets, state.x, geo.volume0, tab.elem_mat,
                                    tab.mat_K, p_source, state.pressure, sv, out)
            else:
                kernels.elastic_stresses(g.elem_start, g.elem_stop, geo.tets, state.x, geo.volume0, geo.dref_inv,
                                         tab.elem_mat, tab.mat_K, tab.mat_mu, p_source, state.pressure, out)
        return out


def _nodal_pressure_source(model: Model, state: State, g) -> int:
    """For a tet4-anp group: current element volumes and the averaged nodal pressures into
    state.vol_cur and state.pressure, and 1 (the kernels read the nodal pressure); else 0."""
    if not g.nodal_pressure:
        return 0
    top = model.topology
    kernels.element_volumes(g.elem_start, g.elem_stop, model.geometry.tets, state.x, state.vol_cur)
    kernels.nodal_pressures(g.node_start, g.node_stop, top.node_ptr, top.node_elems, state.vol_cur,
                            top.node_volume0, top.node_K, state.pressure)
    return 1
