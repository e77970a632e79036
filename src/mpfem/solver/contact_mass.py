"""Contact-aware selective mass scaling: mass added to the nodes in contact, as they come into
contact, so that the penalty springs never set the increment (the idea of Abaqus/Explicit's
contact-aware selective mass scaling). The springs keep their geometric stiffness (and accuracy);
only the nodes that carry them get heavier.

The solver bounds a node a that carries penalty springs (row sum k_a, N/mm, over every term) by
Gershgorin (``penalty_increment``)::

    omega_a^2 = (R_a + k_a) / m_a,   R_a = m0_a (2 / dt_a)^2

R_a the row of its elements (dt_a the smallest element increment around it, m0_a its mass after
the model's own mass scaling), m_a its current mass. The increment the solver takes is
dt = min(safety * dt_stable, dt_target), so the springs leave the target alone when
omega_a <= omega_max = 2 safety / dt_target; each node with springs gets the mass

    m_a = max(m_a, (R_a + k_a) / omega_max^2, w_a / omega_s^2)     (t; never less than m0_a)

with w_a (N/mm) the walls' part of k_a and omega_s = SPRING_OMEGA_DT / dt_target the highest
frequency of a node on its wall springs alone, at every step (``apply``, after the other terms),
before the kick. dt_target is the model's mass-scaling target (``model.masses.target_dt``) or, without one, safety times the smallest
element increment (then contact never cuts the elements' increment).

Why omega_s (the f = 10 blow-up): sized by the stability bound alone, a node whose springs are
much stiffer than its elements (k_a >> R_a: every contact node at a stiff penalty) sits at
omega dt = 2 safety = 1.8 on its springs. The increment is then stable, but a contact that opens
and closes within a few increments (an impact, chatter at a contact's rim) is integrated with a
large restitution error: a one-node oscillator k, m entering a unilateral spring at speed v
leaves it, by central differences, at e v with e over the entry phase 0.45-2.24 (mean 1.35) at
omega dt 1.8, 0.90-1.11 (mean 1.006) at 0.9, 0.98-1.03 (mean 1.000) at 0.6. Each impact gains
energy on average, and the compaction cell at contact scale 10 (walls 20) gained 40 % of the
wall work in its first 100 steps of contact and stopped on its energy check at rho 0.457
(tests/solver/test_contact_mass.py ``test_impact_through_stiff_springs_creates_no_energy``: a
block thrown at a wall gains 29 % of its energy sized for stability only, 0.5 % with omega_s).
The cap is on the walls' springs: the blow-up was at the moving wall, which meets the packing at
the loading speed; capping the particle pairs' rows too (Gershgorin rows, 2.5 k per pair) gave
the same compaction curve within 1-10 % (the most at rho 0.6) with 28.5x the model's mass added
instead of 11.9x and ALLKE/ALLIE 8.9 % instead of 4.9 % (docs/performance.md).

Which springs count (contact awareness): particle contact's rows (``penalty_springs`` of a term
with ``springs_changed``: the pair slots within its broad-phase skin, acting now or about to);
a wall's (plane, cylinder, symmetry plane) spring on a node only while the node's gap (``gap``,
mm, the wall's own at this step) is below ``WALL_SKIN_FRACTION`` of the median surface edge, the
broad phase's skin; not the walls' own, wider reach (WALL_SPRING_REACH_EDGES, contact.walls),
which would make heavy the nodes a median edge from a wall that never touch it. In the periodic
cell (contact.periodic) the particle contact's rows come with every ghost node's row folded onto
its source node: a ghost moves with its source and has its mass, so the mass added to a real
node is that of all its images too, and a node touching its own image counts both ends of the
spring; the cell's drive moves only the images, which carry no mass of their own. A node away
from every wall and particle carries no spring and keeps its mass. Since the sum is taken every
step and a node cannot cross the skin in one increment (a wall's travel per increment is bounded
by ``increment_bound``), every node whose spring acts at a kick has its mass by then.

Mass is only ever added during a run, never taken back when a node leaves contact: a lighter
node would raise the frequencies the global estimator (solver.increment) measured with it heavy,
and the estimate is only repeated every few hundred steps, while with masses that only grow
every earlier estimate stays an upper bound of lambda_max(M^-1 K) (a heavier M lowers every
eigenvalue). In closed-die compaction a contact, once made, stays.

Momentum: a node's mass grows from m to m' at t with its momentum kept, v' = m v / m' (v the
half-step velocity), so sum m v is the same to round-off. The on-step momentum p = m v + dt/2 f
is kept too, so the on-step kinetic energy (the solver's ALLKE) changes by

    dE = |p|^2 / 2 (1 / m' - 1 / m)   (mJ, <= 0: the accretion is perfectly inelastic)

which this term books as its ALLWK (the work of the mass change on the body), so ETOTAL stays
balanced. Summary (top level): ``contact_added_mass_max`` / ``contact_added_mass_final`` (the
added mass over the model's mass after its own mass scaling, largest over the run and at the
end; equal, since mass only grows), ``contact_mass_nodes`` (nodes made heavier),
``contact_mass_energy`` (-ALLWK, mJ) and ``contact_mass_target_dt`` (s). History
(``history["terms"]["contact_mass"]``): ``added_mass`` (the same fraction) and ``nodes``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numba import prange

from mpfem.contact._kernels import BLOCK_NODES
from mpfem.contact.penalty import DEFAULT_SKIN_FRACTION
from mpfem.contact.term_state import CheckpointedTerm
from mpfem.contact.walls import median_surface_edge
from mpfem.solver._kernels import add_springs
from mpfem.solver.model import INDEX

#: A wall's spring counts on a node once the node's gap is below this fraction of the median
#: surface edge: the broad phase's default skin fraction, so walls and particles count the nodes
#: about to touch alike (a node moves far less than this in one increment).
WALL_SKIN_FRACTION = DEFAULT_SKIN_FRACTION
#: A node on its wall springs alone (w_a over its mass) oscillates at most at this omega dt_target:
#: a penalty contact that opens and closes within a few increments (an impact, chatter) is
#: integrated by central differences with a restitution error that grows steeply with omega dt
#: (module docstring); sized only for stability a wall's node would sit at omega dt = 2 safety =
#: 1.8, where an impact returns on average 1.35x its speed. At omega dt <= 0.9 the one-node
#: oscillator's energy ratio e^2, averaged over the entry phase, is at most 1.015 (1.066 at 1.2).
SPRING_OMEGA_DT = 0.9


@nb.njit(cache=True)
def add_near_springs(nodes, k, gap, skin, k_row):
    """k_row[nodes[i]] += k[i] for the nodes whose gap (mm) is below ``skin`` (mm): a wall's
    springs on the nodes touching or about to touch it."""
    for i in range(nodes.shape[0]):
        if gap[i] < skin:
            k_row[nodes[i]] += k[i]


@nb.njit(cache=True, parallel=True)
def grow_masses(k_row, k_wall, rows_at, rows, headroom, rows_used, row0, mass0, mass, inv_mass, v, force, half_dt,
                omega2_max, omega2_spring, grew, node_energy, node_added, block_grown, block_new, block_omega2):
    """Masses for the springs in ``k_row`` (module docstring), momentum kept; clears k_row and
    k_wall (the walls' part of k_row, N/mm, whose own frequency is held at omega2_spring).

    Particle contact's rows added on the way (``rows_at`` (n,) of size n, else empty: none):
    node a with rows_at[a] = j >= 0 has rows_used[j] = headroom rows[j] written and added to
    k_row[a] here, last (what ``ParticleContact.row_springs`` and ``add_springs`` would do before
    the call, when its rows are the last springs added: the same sums, one pass less).

    For every node with k_row > 0: m_req = max((row0 + k_row) / omega2_max, k_wall / omega2_spring)
    (1/s^2 both); where m_req > m, the
    on-step momentum p = m v + half_dt f is kept (v <- v m / m_req), the kinetic energy change
    dE = |p|^2 (1/m_req - 1/m) / 2 is summed, m <- m_req. Returns (dE mJ, mass added t, nodes
    made heavier for the first time, largest (row0 + k_row) / m over the nodes with springs,
    1/s^2).

    Block-parallel (blocks of BLOCK_NODES nodes), the same bits on any thread count: each node is
    updated by one loop index; the counts and the maximum are order-free, and dE and the mass
    added are summed afterwards serially in node order over the nodes made heavier (kept per
    node by the parallel pass), the order of a serial pass.

    Scratch (the caller's, kept between calls, no allocation here): grew (n,) int8, all 0 on
    entry and left so (the serial sum clears the flags it reads); node_energy, node_added (n,)
    (read only where grew); block_grown, block_new (n_blocks,) int64 and block_omega2
    (n_blocks,), n_blocks = ceil(n / BLOCK_NODES), overwritten.
    """
    n = k_row.shape[0]
    n_blocks = (n + BLOCK_NODES - 1) // BLOCK_NODES
    with_rows = rows_at.shape[0] > 0
    for blk in prange(n_blocks):
        grown = 0
        new = 0
        w2_max = 0.0
        for a in range(blk * BLOCK_NODES, min(n, (blk + 1) * BLOCK_NODES)):
            k = k_row[a]
            if with_rows:
                j = rows_at[a]
                if j >= 0:
                    r = rows[j] * headroom
                    rows_used[j] = r
                    k += r
            if k <= 0.0:
                continue
            k_row[a] = 0.0
            need = max((row0[a] + k) / omega2_max, k_wall[a] / omega2_spring)
            k_wall[a] = 0.0
            m = mass[a]
            if need > m:
                p2 = 0.0
                for i in range(3):
                    p = m * v[a, i] + half_dt * force[a, i]
                    p2 += p * p
                    v[a, i] *= m / need
                node_energy[a] = 0.5 * p2 * (1.0 / need - 1.0 / m)
                node_added[a] = need - m
                grew[a] = 1
                grown += 1
                if m == mass0[a]:
                    new += 1
                mass[a] = need
                inv_mass[a] = 1.0 / need
                m = need
            w2 = (row0[a] + k) / m
            if w2 > w2_max:
                w2_max = w2
        block_grown[blk] = grown
        block_new[blk] = new
        block_omega2[blk] = w2_max
    d_energy = 0.0
    added = 0.0
    new_nodes = 0
    omega2 = 0.0
    for blk in range(n_blocks):
        new_nodes += block_new[blk]
        omega2 = max(omega2, block_omega2[blk])
        if block_grown[blk] == 0:
            continue
        for a in range(blk * BLOCK_NODES, min(n, (blk + 1) * BLOCK_NODES)):
            if grew[a]:
                d_energy += node_energy[a]
                added += node_added[a]
                grew[a] = 0
    return d_energy, added, new_nodes, omega2


def no_rows() -> tuple:
    """The ``rows_at, rows, headroom, rows_used`` arguments of ``grow_masses`` for no rows."""
    return np.zeros(0, dtype=INDEX), np.zeros(0), 0.0, np.zeros(0)


def grow_scratch(n: int) -> tuple:
    """The scratch arrays of ``grow_masses`` for n nodes (made once per model: a step allocates
    nothing)."""
    n_blocks = (n + BLOCK_NODES - 1) // BLOCK_NODES
    return (np.zeros(n, dtype=np.int8), np.empty(n), np.empty(n), np.zeros(n_blocks, dtype=np.int64),
            np.zeros(n_blocks, dtype=np.int64), np.zeros(n_blocks))


class ContactMassScaling(CheckpointedTerm):
    """Contact-aware selective mass scaling over the spring terms ``terms`` (module docstring).

    The Simulation appends it after its terms (``contact_mass_scaling=True``), on a model of its
    own masses; its ``penalty_increment`` replaces the solver's (``replaces_penalty_increment``).
    """

    name = "contact_mass"
    kind = "mass"
    #: the solver asks this term for the penalty increment (solver.simulation.penalty_increment)
    replaces_penalty_increment = True
    #: its summary keys go to the top level of the run summary
    top_level_summary = True
    CHECKPOINT_STATE = ("mass", "inv_mass", "_work", "_added", "_nodes", "_omega2")

    def __init__(self, terms, dt_safety: float):
        self.spring_omega_dt = SPRING_OMEGA_DT
        self.terms = [t for t in terms if hasattr(t, "penalty_springs")]
        self.others = [t for t in terms if not hasattr(t, "penalty_springs")]
        self.dt_safety = float(dt_safety)
        self._bounds = None

    def bind(self, model) -> None:
        self.mass, self.inv_mass = model.masses.mass, model.masses.inv_mass  # updated in place
        self.mass0 = model.masses.mass.copy()
        self.model_mass = float(self.mass0.sum())
        self.row0 = np.ascontiguousarray(self.mass0 * (2.0 / model.node_stable_increments()) ** 2)
        target = model.masses.target_dt
        if target is None:
            target = self.dt_safety * float(model.element_stable_increments().min())
        self.target_dt = float(target)
        self.omega2_max = (2.0 * self.dt_safety / self.target_dt) ** 2
        self.omega2_spring = (self.spring_omega_dt / self.target_dt) ** 2
        self.skin = WALL_SKIN_FRACTION * median_surface_edge(model)
        self.k_row = np.zeros(model.n_nodes)
        self.k_wall = np.zeros(model.n_nodes)
        self._scratch = grow_scratch(model.n_nodes)
        # particle contact's rows go into grow_masses when no springs are added after them
        rows = [t for t in self.terms if hasattr(t, "spring_rows")]
        self._fused = rows[0] if len(rows) == 1 and self.terms[-1] is rows[0] else None
        self._no_rows = no_rows()
        self._work = self._added = 0.0
        self._nodes = 0
        self._omega2 = 0.0

    def apply(self, model, state) -> None:
        k_row = self.k_row
        rows = self._no_rows
        for term in self.terms:
            if term is self._fused:  # its rows (by its node -> slave map) added inside grow_masses
                rows = term.spring_rows()
                continue
            skin_springs = getattr(term, "add_skin_springs", None)
            if skin_springs is not None:  # a plane or cylinder wall: the add_near_springs pair below, over its looped nodes
                skin_springs(self.skin, k_row, self.k_wall)
                continue
            row_springs = getattr(term, "row_springs", None)
            if row_springs is not None:  # particle contact: its rows of the skin's slots, added without a copy
                add_springs(k_row, *row_springs())
                continue
            nodes, k = term.penalty_springs(model)
            gap = getattr(term, "gap", None)
            if gap is not None and gap.shape == nodes.shape:  # a wall: its springs within the skin
                add_near_springs(nodes, k, gap, self.skin, k_row)
                add_near_springs(nodes, k, gap, self.skin, self.k_wall)
            else:  # the periodic cell's contact (its ghosts' rows folded), or a term whose contact is unknown
                add_springs(k_row, nodes, k)
        d_energy, added, new_nodes, self._omega2 = grow_masses(
            k_row, self.k_wall, *rows, self.row0, self.mass0, self.mass, self.inv_mass, state.v, state.force,
            0.5 * state.dt, self.omega2_max, self.omega2_spring, *self._scratch)
        self._work += d_energy
        self._added += added
        self._nodes += new_nodes

    def springs_changed(self) -> bool:
        """Always: the springs and masses are taken again at every step."""
        return True

    def penalty_increment(self, model) -> float:
        """The increment (s) the springs allow with the added masses, and the other terms'
        bounds (walls' travel, terms without springs): what ``penalty_increment`` gives."""
        if self._bounds is None:
            bounds = [math.inf] + [t.stable_dt(model) for t in self.others if t is not self]
            bounds += [t.increment_bound(model) for t in self.terms if hasattr(t, "increment_bound")]
            self._bounds = min(bounds)
        springs = 2.0 / math.sqrt(self._omega2) if self._omega2 > 0.0 else math.inf
        return min(self._bounds, springs)

    def stable_dt(self, model) -> float:
        return self.penalty_increment(model)

    @property
    def added_mass_fraction(self) -> float:
        """Mass added so far over the model's mass (after its own mass scaling)."""
        return self._added / self.model_mass

    def energies(self) -> dict[str, float]:
        return {"ALLWK": self._work}

    def record(self) -> dict:
        return {"added_mass": self.added_mass_fraction, "nodes": self._nodes}

    def summary(self) -> dict:
        return {"contact_added_mass_max": self.added_mass_fraction,
                "contact_added_mass_final": self.added_mass_fraction,
                "contact_mass_nodes": self._nodes, "contact_mass_energy": -self._work,
                "contact_mass_target_dt": self.target_dt}
