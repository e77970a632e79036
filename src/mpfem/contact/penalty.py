"""Particle-particle contact: two-pass penalty node-to-surface with Coulomb friction.

Every surface node of a contacting part is a slave node and every surface triangle a master
facet; a slave node is tested against the facets of the *other* parts it may touch, so each
pair of surfaces is treated twice (each side slave once, master once) and neither penetrates
the other. Pairs are (slave node, other part), each with the closest facet of that part, so a
node where three particles meet feels both neighbours. The kernels and their equations
(closest point, gap, normal, friction return map, energies) are in
``mpfem.contact._kernels``; the broad phase and the pair slots in ``mpfem.contact.search``.

Penalty stiffness of a pair (slave node s, master facet t), the LS-DYNA SOFT=0 form::

    k_t = penalty_scale * K_e A_t^2 / V_e        (N/mm) of facet t and its element e
    k_s = max over the facets t' around s of k_t'   (the slave node's own stiffness)
    k   = min(k_t, k_s)

K_e the bulk modulus, V_e the reference volume of the facet's element, A_t its reference area.
The default scale (``DEFAULT_PENALTY_SCALE``) comes from the Hertz-pair study in
docs/contact.md. Taking the smaller of the two sides keeps the spring local.

The master's k_t jumps where the closest point crosses an edge between facets of different
k_t (the gap is continuous there, the spring is not), so a loaded node that slides over an edge,
or rests on it, sees its force jump by the ratio of the two facets' springs. With
``master_stiffness="nodal"`` (the default; "facet" is the rule above) the master's stiffness is
instead interpolated at the closest point from a per-node value, the mean k_t of the facets
around each node::

    k_m = sum_i w_i k_v,i,   k_v,i = mean of k_t' over the facets t' around node i,   k = min(k_m, k_s)

continuous across the master's edges and vertices (w the closest point's weights; on a mesh of
equal facets k_m = k_t). Measured: one frictionless sphere (mesh 0.15) in the periodic cell rests
on its image with loaded nodes on master edges; with the facet rule such a node's force jumped
by 24 % across the edge at every increment (a chatter that the bulk viscosity damped while the
energy balance drifted by 10 % of the work, and then blew up in the moduli probe); with the nodal
rule the balance holds to 0.1 % (docs/compaction.md, "The moduli probe").

With ``stiffness="mass"`` (LS-DYNA SOFT=1, OpenRadioss TYPE24/25) the springs come from the node
masses and the increment instead::

    k_t = s m_t / dt^2,  m_t = min of the (scaled) masses of facet t's nodes
    k_s = s m_s / dt^2,  k = min(k_t, k_s)           (the smaller side's mass)

s = ``penalty_scale`` (default ``DEFAULT_MASS_PENALTY_SCALE``), dt the mass-scaling target
(``model.masses.target_dt``) or, without one, ``MASS_PENALTY_DT_SAFETY`` times the smallest element
increment. Each pair adds at most 2 s m / dt^2 to a node's row (Gershgorin), a fixed fraction
s / 2 of (2 / dt)^2 per pair: such springs never cut the increment while their rows stay below
``1 - (dt omega_e / 2)^2`` of (2 / dt)^2 (``stiffness_margin``, the solver's penalty_increment).

Stable increment: the springs of every pair slot (a slave node within the broad-phase skin of
another part's facets: every pair that may act before the next rebuild, acting now or not,
with its nearest facet of now) give each contact node a row sum (Gershgorin) of 2 k as the
slave of a pair and 2 w_i k as node i of a pair's master facet (``scatter``), summed over all
its pairs; ``penalty_springs`` hands ROW_SUM_HEADROOM times these rows to the solver, which
adds the walls' springs and takes omega_a^2 = (2 / dt_a)^2 + row_a / m_a. The term says
``springs_changed()`` after a broad-phase rebuild and whenever some node's row sum outgrew the
one handed out (the nearest facets and their weights move), and the solver then recomputes the
increment before using it. Counting the pairs about to close, not only those acting, matters:
a pair that closes during an increment chosen without its spring is kicked with that increment
(the 1000x contact-penalty case of the stability suite blew up in 20 steps that way).

Initial overlaps (``relieve_initial_overlaps(time)``): the pairs that penetrate at the first
step start with a zero normal spring, which grows to k over the given time::

    k_n = phi(s) k,   phi(s) = (3 s^2 - 2 s^3) 10^(-D (1 - s)),   s = t / time,  D = INITIAL_OVERLAP_RAMP_DECADES

The parts are pushed apart by a force that rises from zero, and stay in contact while it
rises (an offset of the gap that decays would leave them at g = 0, where they chatter in and
out of contact at every step). The ramp is geometric (D decades) because the push happens
where k_n passes the parts' own stiffness, a small fraction of k: a plain smooth step would
push them within its first few per cent. The work of the growing spring is booked as ALLWK of
this term, so the energy balance holds. The solver gives ``INITIAL_OVERLAP_RELIEF_FRACTION``
of the run's duration.

Energies: ALLCE the stored penalty energy of the active pairs (normal + elastic stick),
ALLFD the cumulative friction dissipation (>= 0, non-decreasing), ALLWK the work of the
initial-overlap offsets (zero without them).
"""

from __future__ import annotations

import math

import numpy as np

from mpfem.contact import _kernels as CK
from mpfem.contact.search import BroadPhase
from mpfem.contact.term_state import CheckpointedTerm
from mpfem.errors import InputError

#: Default penalty scale f in k = f K A^2 / V. At f = 10 the penalty compliance is ~1 % of the
#: Hertz contact's on meshes with 3+ facets across the contact radius (docs/contact.md). A rigid
#: wall that stands for the mirror image of particles in contact at f (a symmetry plane) needs
#: the scale MIRROR_WALL_SCALE_FACTOR f = 2 f (mpfem.contact.walls; docs/contact.md "Walls as
#: mirrors"); the walls' own default is that of a rigid tool.
DEFAULT_PENALTY_SCALE = 10.0

#: How a penalty spring is sized: "geometric" k = f K A^2 / V (the element's stiffness), "mass"
#: k = s m / dt^2 (the node's mass and the increment: contact never sets the increment).
STIFFNESS_KINDS = ("geometric", "mass")

#: How the master side's stiffness of a pair is taken: "facet" k_t of the closest point's facet,
#: "nodal" the closest point's interpolation of the facets' mean around each node (module docstring).
MASTER_STIFFNESS_KINDS = ("facet", "nodal")
#: The default: "nodal" everywhere (walls, die and periodic cells, scenes). The facet rule's
#: spring jumps under round-off where a loaded node's closest point sits on a master edge (one
#: sphere on its periodic image: 24 %, a chatter that drifted the energy balance by 10 % of the
#: work); the nodal rule moves the Hertz pair by 0.004 points and the default compaction job's
#: Sigma_a at rho 0.85 by 0.1 % (docs/contact.md, "Master stiffness"). "facet" reproduces older results.
DEFAULT_MASTER_STIFFNESS = "nodal"

#: Default s in k = s m / dt^2 (``stiffness="mass"``): LS-DYNA's SOFSCL default. One pair adds
#: 2 s = 0.2 (with the row headroom 0.25) of 1/dt^2 to a node's k/m, against the 4/dt^2 of the
#: stability limit; the penetration under a force F is F dt^2 / (s m).
DEFAULT_MASS_PENALTY_SCALE = 0.1

#: Without a mass-scaling target the mass-based springs use this fraction of the smallest
#: element increment as dt (the solver's usual dt_safety).
MASS_PENALTY_DT_SAFETY = 0.9

#: Default skin as a fraction of the median surface-triangle edge: candidate boxes grow by the
#: skin and the list is rebuilt after a node moved skin / 2 (docs/contact.md has the trade-off).
DEFAULT_SKIN_FRACTION = 0.3

#: The row sums handed to the solver are this factor times the current ones: a node's springs may
#: grow this much (deeper contact moves the weights w_i) before the increment must be recomputed.
ROW_SUM_HEADROOM = 1.25

#: Initially penetrating pairs get their normal spring ramped up over this fraction of the run's
#: duration (smooth step): slowly against the parts' wave transit time, so that the push is
#: quasi-static (a ramp over a fixed number of steps is an impact on a fine mesh).
INITIAL_OVERLAP_RELIEF_FRACTION = 0.5

#: Decades of the geometric ramp of the initially penetrating pairs' springs (module docstring):
#: the push comes where k_n meets the parts' stiffness, 1e-3 to 1e-2 k in the stability suite's
#: block on a base, well inside the ramp's 1e-4 to 1.
INITIAL_OVERLAP_RAMP_DECADES = 4.0

#: The initial-overlap check looks this many median surface edges deep (its skin): a node
#: deeper inside another part than that is not seen (the broad phase lists only the facets
#: whose box, grown by the skin, holds the node).
INITIAL_OVERLAP_PROBE_EDGES = 2.0

#: With initial overlaps to push out, the skin grows to this multiple of the deepest one.
INITIAL_OVERLAP_SKIN_MARGIN = 1.5

#: How the narrow phase visits the pair slots between broad-phase builds: "all" every slot at
#: every step (the rule before session 6), "active" only the slots that may touch their part
#: now, by a bound on the parts' relative motion since each slot was last found clear
#: (mpfem.contact._kernels, "Slots that cannot act"; docs/performance.md "Contact at scale").
#: "active" by default since session 6: the acting pairs' forces are the same bits, the run's
#: bits change only through the skipped slots' springs in the contact-mass rows (default job:
#: Sigma_a within 0.1 %, 37 % of the slot-steps visited; 216 particles: contact 91 -> 63 CPU s).
NARROW_PHASE_KINDS = ("all", "active")
DEFAULT_NARROW_PHASE = "active"

#: A slot is skipped while its clearance bound stays above this fraction of the skin: far above
#: the round-off of the gaps (1e-16 of the coordinates), far below a node's travel per increment.
CLEARANCE_MARGIN_SKINS = 1e-6

#: Columns of the per-slot history: tangential force (0-2, N), initial-overlap flag (3), the
#: gap of the previous step (4, mm).
HISTORY_COLUMNS = 5

#: Columns of a slot's master record (``CK.pair_forces``, ``CK.scatter``): the spring k (N/mm),
#: the nearest facet's weights w_0..w_2, the force on the slave node f_x..f_z (N).
MASTER_RECORD_COLUMNS = 7
#: Columns of a slot's master record of nodes (int32): the nearest facet's model nodes (0-2, -1
#: without one), 1 if the slot acts on it else 0 (3).
MASTER_RECORD_NODES = 4
#: The term's attributes that hold the master records and their layout: derived (from the slot
#: buffers and the broad phase's layout), left out of checkpoints.
MASTER_RECORD_STATE = ("part_master_ptr", "master_pos", "m_node", "m_val")


class ParticleContact(CheckpointedTerm):
    """Penalty contact between the surfaces of different parts (a solver term).

    friction: Coulomb coefficient mu between particles (0: frictionless kernel).
    penalty_scale: f in k = f K A^2 / V of the master facet (default ``DEFAULT_PENALTY_SCALE``);
                   with ``stiffness="mass"`` s in k = s m / dt^2 (default ``DEFAULT_MASS_PENALTY_SCALE``).
    stiffness: "geometric" (default) or "mass" (module docstring).
    tau_max: cap on the shear traction (MPa), |f_t| <= tau_max A_s with A_s the slave node's
             tributary area; None for no cap (Procopio & Zavaliangos: sigma_y / sqrt(3)).
    skin: broad-phase skin (mm); None for ``DEFAULT_SKIN_FRACTION`` of the median surface edge.
    pairs: [(part_a, part_b), ...] part names that may touch; None for every pair of parts.
    master_stiffness: "nodal" (default, the master's stiffness continuous across its edges) or
                      "facet" (k_t of the closest facet, the rule before 2026-12-15; module docstring).
    narrow_phase: "active" (default: only the slots that may touch between builds) or "all"
                  (every pair slot at every step, the rule before session 6); ``NARROW_PHASE_KINDS``.
    """

    name = "contact"
    kind = "contact"
    #: checkpoints save every array and number of the term and of its broad phase (the pair
    #: buffers change shape with the contact implementation; see mpfem.contact.term_state)
    CHECKPOINT_STATE = None

    def __init__(self, friction: float = 0.0, penalty_scale: float | None = None,
                 tau_max: float | None = None, skin: float | None = None, pairs=None,
                 stiffness: str = "geometric", master_stiffness: str = DEFAULT_MASTER_STIFFNESS,
                 narrow_phase: str = DEFAULT_NARROW_PHASE):
        if narrow_phase not in NARROW_PHASE_KINDS:
            raise InputError("contact.narrow_phase", f"must be one of {NARROW_PHASE_KINDS}, got {narrow_phase!r}",
                             '"all" (every pair slot at every step) or "active" (the slots that may touch)')
        if master_stiffness not in MASTER_STIFFNESS_KINDS:
            raise InputError("contact.master_stiffness", f"must be one of {MASTER_STIFFNESS_KINDS}, got "
                             f"{master_stiffness!r}", '"facet" (k of the closest facet) or "nodal" (continuous)')
        if stiffness not in STIFFNESS_KINDS:
            raise InputError("contact.stiffness", f"must be one of {STIFFNESS_KINDS}, got {stiffness!r}",
                             '"geometric" (k = f K A^2 / V) or "mass" (k = s m / dt^2)')
        if penalty_scale is None:
            penalty_scale = DEFAULT_MASS_PENALTY_SCALE if stiffness == "mass" else DEFAULT_PENALTY_SCALE
        if not (friction >= 0.0 and math.isfinite(friction)):
            raise InputError("contact.friction", f"must be a finite number >= 0, got {friction}")
        if not (penalty_scale > 0.0 and math.isfinite(penalty_scale)):
            raise InputError("contact.penalty_scale", f"must be > 0, got {penalty_scale}",
                             f"the default is {DEFAULT_PENALTY_SCALE}")
        if tau_max is not None and not (tau_max > 0.0):
            raise InputError("contact.tau_max", f"must be > 0 (MPa), got {tau_max}",
                             "leave it out for no cap; Procopio & Zavaliangos used sigma_y / sqrt(3)")
        if skin is not None and not (skin > 0.0 and math.isfinite(skin)):
            raise InputError("contact.skin", f"must be > 0 (mm), got {skin}", "leave it out for the default")
        if pairs is not None:
            pairs = [tuple(p) for p in pairs]
            if any(len(p) != 2 for p in pairs):
                raise InputError("contact.pairs", "each entry must be two part names", 'e.g. [["a", "b"]]')
        self.friction = float(friction)
        self.penalty_scale = float(penalty_scale)
        self.stiffness = stiffness
        self.master_stiffness = master_stiffness
        self.narrow_phase = narrow_phase
        #: mass-based springs spend the solver's dt_safety margin (penalty_increment)
        self.stiffness_margin = stiffness == "mass"
        self.tau_max = None if tau_max is None else float(tau_max)
        self.skin = None if skin is None else float(skin)
        self.pairs = pairs
        self._bound = False

    # -- set-up ---------------------------------------------------------------------------------
    def _allowed(self, model) -> np.ndarray:
        P = len(model.parts)
        allowed = np.zeros((P, P), dtype=np.int8)
        if self.pairs is None:
            allowed[:] = 1
        else:
            for a, b in self.pairs:
                ia, ib = model.part_index(a), model.part_index(b)
                if ia == ib:
                    raise InputError("contact.pairs", f"({a!r}, {b!r}): a part does not contact itself",
                                     "self-contact is not supported")
                allowed[ia, ib] = allowed[ib, ia] = 1
        np.fill_diagonal(allowed, 0)
        return allowed

    def bind(self, model) -> None:
        allowed = self._allowed(model)
        active_parts = np.flatnonzero(allowed.any(axis=1))
        tris_all, owner_all, part_all = model.surface_triangles, model.surface_owner, model.surface_part
        keep = np.isin(part_all, active_parts)
        tris = np.ascontiguousarray(tris_all[keep])
        owner = np.ascontiguousarray(owner_all[keep])
        tri_part = np.ascontiguousarray(part_all[keep])
        X = model.geometry.X
        p = X[tris]
        e01, e02, e12 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], p[:, 2] - p[:, 1]
        area = 0.5 * np.linalg.norm(np.cross(e01, e02), axis=1)
        edges = np.stack([np.linalg.norm(e, axis=1) for e in (e01, e02, e12)], axis=1)
        self.tris, self.tri_part = tris, tri_part
        self.tri_size = np.ascontiguousarray(edges.mean(axis=1))
        slaves, inverse = np.unique(tris, return_inverse=True)
        inverse = inverse.reshape(-1, 3)
        if self.stiffness == "mass":
            mass_scale = self.penalty_scale / mass_penalty_increment(model) ** 2
            self.k_tri = np.ascontiguousarray(mass_scale * model.masses.mass[tris].min(axis=1))
        else:
            self.k_tri = np.ascontiguousarray(
                self.penalty_scale * model.bulk_modulus_of_elements(owner) * area**2 / model.geometry.volume0[owner])
        self.tri_local = np.ascontiguousarray(inverse, dtype=np.int64)
        self.tri_nbr = _edge_neighbours(inverse)
        self.vt_ptr, self.vt_tri = _vertex_triangles(inverse, slaves.size)
        self.slaves = np.ascontiguousarray(slaves, dtype=np.int64)
        self.slave_part = np.ascontiguousarray(model.topology.node_part[self.slaves], dtype=np.int64)
        self.area = np.ascontiguousarray(np.bincount(inverse.ravel(), weights=np.repeat(area / 3.0, 3),
                                                     minlength=slaves.size))
        self.median_edge = float(np.median(edges)) if tris.size else 0.0
        skin = self.skin
        if skin is None:
            skin = DEFAULT_SKIN_FRACTION * self.median_edge
        self.skin_used = skin
        self._topology = (self.tri_nbr, self.tri_local, self.vt_ptr, self.vt_tri)
        self.search = BroadPhase(tris, tri_part, self.slaves, self.slave_part, allowed, skin)
        s = self.slaves.size
        k_node = np.zeros(s)
        if self.stiffness == "mass":
            k_node[:] = mass_scale * model.masses.mass[slaves]
        else:
            np.maximum.at(k_node, inverse, self.k_tri[:, None])
        self.k_node = np.ascontiguousarray(k_node)
        self.k_at_node = np.zeros(0)  # "facet": the kernel takes k_tri
        if self.master_stiffness == "nodal":  # the mean of the facets' k around each surface node
            facets_around = np.bincount(inverse.ravel(), minlength=s)
            k_sum = np.bincount(inverse.ravel(), weights=np.repeat(self.k_tri, 3), minlength=s)
            self.k_at_node = np.zeros(model.n_nodes)
            self.k_at_node[slaves] = k_sum / np.maximum(facets_around, 1)
        self.row = np.zeros(s)
        self.row_used = np.zeros(s)
        self.node_slave = np.full(model.n_nodes, -1, dtype=np.int32)  # model node -> slave index (CK.scatter)
        self.node_slave[self.slaves] = np.arange(s, dtype=np.int32)
        n_parts = int(self.slave_part.max()) + 1 if s else 0
        self.part_shift = np.zeros((n_parts, 3))
        self.part_spread = np.zeros(n_parts)
        self.part_slave_ptr, self.part_slave = part_members(self.slave_part, n_parts)
        self.n_slot_visits = 0
        self.n_slot_steps = 0
        self._resize_slots(0)
        self.hist = np.zeros((0, HISTORY_COLUMNS))
        # the slot layout (CSR slave -> other parts) the friction history ``hist`` is laid out in;
        # arrays, not a tuple, so that checkpoints (``contact.term_state``) carry them
        self.hist_slot_ptr = np.zeros(s + 1, dtype=np.int64)
        self.hist_slot_part = np.zeros(0, dtype=np.int64)
        self.slot_slave = np.zeros(0, dtype=np.int64)
        self.part_slot_ptr = np.zeros(n_parts + 1, dtype=np.int64)
        self.part_slot = np.zeros(0, dtype=np.int64)
        self._changed = True
        self.n_refreshes = 0
        self._relief_time = 0.0
        self._relief = 0.0
        self._E = 0.0
        self._FD = 0.0
        self._WK = 0.0
        self._n_active = 0
        self._pen = 0.0
        self._frac = 0.0
        self._pen_max = 0.0
        self._frac_max = 0.0
        self._bound = True

    def _resize_slots(self, n: int) -> None:
        self.p_near = np.full(n, -1, dtype=np.int64)
        self.p_tri = np.full(n, -1, dtype=np.int64)
        self.p_w = np.zeros((n, 3))
        self.p_f = np.zeros((n, 3))
        self.p_fn = np.zeros(n)
        self.p_g = np.zeros(n)
        self.p_k = np.zeros(n)
        self.p_e = np.zeros(n)
        self.p_d = np.zeros(n)
        self.p_dw = np.zeros(n)
        skipping = self.narrow_phase == "active"
        self.p_clear = np.full(n if skipping else 0, -np.inf)  # every slot is evaluated after a build
        self.p_rel = np.zeros((n if skipping else 0, 3))
        self.p_eval = np.zeros(n if skipping else 0, dtype=np.int8)
        self._resize_master_records()

    def _resize_master_records(self) -> None:
        """The master records in the broad phase's slot layout (``CK.master_order``), made from
        the slot buffers (``CK.master_records``): after a relayout (fresh buffers) and after a
        restore (checkpoints do not carry them). ``CK.pair_forces`` keeps them up to date
        beside the slot buffers; ``CK.scatter``'s master side reads them in sequence."""
        n = self.p_near.shape[0]
        self.part_master_ptr, self.master_pos = CK.master_order(self.search.slot_part, self.part_shift.shape[0])
        self.m_node = np.full((n, MASTER_RECORD_NODES), -1, dtype=np.int32)
        self.m_val = np.zeros((n, MASTER_RECORD_COLUMNS))
        CK.master_records(self.master_pos, self.tris, self.p_near, self.p_tri, self.p_k, self.p_w,
                          self.p_f, self.m_node, self.m_val)

    def _relayout(self) -> None:
        """After a broad-phase rebuild: size the slot buffers, carry the slot history over."""
        bp = self.search
        n = bp.n_slots
        self._resize_slots(n)
        hist = np.zeros((n, HISTORY_COLUMNS))
        CK.carry_slots(self.hist_slot_ptr, self.hist_slot_part, self.hist, bp.slot_ptr, bp.slot_part, hist)
        self.hist = hist
        self.hist_slot_ptr, self.hist_slot_part = bp.slot_ptr, bp.slot_part
        self._make_slot_lists()
        self._changed = True

    def _make_slot_lists(self) -> None:
        bp = self.search
        self.slot_slave, self.part_slot_ptr, self.part_slot = CK.part_slot_lists(
            bp.slot_ptr, bp.slot_part, self.slave_part, self.part_shift.shape[0])

    def _slot_lists(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(slot_slave, part_slot_ptr, part_slot): the part-parallel scatter's lists of the broad
        phase's slot layout (``CK.part_slot_lists``), made at each relayout and carried in the
        checkpoints with the layout; made again here for a layout restored from a checkpoint
        written before session 7, which has none (the freshly bound term's are empty)."""
        if self.part_slot.shape[0] != 2 * self.search.n_slots:
            self._make_slot_lists()
        return self.slot_slave, self.part_slot_ptr, self.part_slot

    # -- Term protocol --------------------------------------------------------------------------
    def stable_dt(self, model) -> float:
        return model.penalty_stable_increment(*self.penalty_springs(model))

    def penalty_springs(self, model) -> tuple[np.ndarray, np.ndarray]:
        """(slave nodes, row sums N/mm): ROW_SUM_HEADROOM times the row sums of the contact
        springs of every pair slot on each node at the last apply (module docstring), which the solver
        adds to the walls' springs on the same node."""
        nodes, k = self.row_springs()
        return nodes, k.copy()

    def springs_changed(self) -> bool:
        """True (once) when the springs outgrew the row sums last handed out, or the pairs were
        re-laid out: the solver must then recompute the penalty increment before the next step."""
        changed, self._changed = self._changed, False
        self.n_refreshes += changed
        return changed

    def relieve_initial_overlaps(self, time: float, depth: float = 0.0) -> None:
        """Start the pairs that penetrate at the first apply with a zero normal spring that grows
        to k over ``time`` seconds (module docstring). ``depth`` (mm), the deepest initial
        overlap: the skin grows to INITIAL_OVERLAP_SKIN_MARGIN times it if smaller, so that the
        broad phase sees every penetrating node (call before the first apply)."""
        if not (time > 0.0 and math.isfinite(time)):
            raise InputError("initial overlap relief", f"needs a positive time (s), got {time}")
        self._relief_time = float(time)
        if INITIAL_OVERLAP_SKIN_MARGIN * depth > self.skin_used:
            self.skin_used = INITIAL_OVERLAP_SKIN_MARGIN * depth
            bp = self.search
            self.search = BroadPhase(bp.tris, bp.tri_part, bp.slaves, bp.slave_part, bp.allowed, self.skin_used)

    def _relief_at(self, t: float) -> float:
        if self._relief_time == 0.0 or t >= self._relief_time:
            return 0.0
        s = t / self._relief_time
        return 1.0 - s * s * (3.0 - 2.0 * s) * 10.0 ** (-INITIAL_OVERLAP_RAMP_DECADES * (1.0 - s))

    def checkpoint_state(self) -> dict:
        """The generic state less what ``restore_state`` derives again: the master records
        (``MASTER_RECORD_STATE``, from the slot buffers, ~80 bytes a slot) and the broad phase's
        candidate corners (``cand_vtx`` = tris[cand_tri], 12 bytes a candidate: ~85 MB of a
        10,000-particle checkpoint)."""
        state = super().checkpoint_state()
        for name in MASTER_RECORD_STATE:
            state.pop(name, None)
        state["search"].pop("cand_vtx", None)
        return state

    def restore_state(self, saved: dict) -> None:
        super().restore_state(saved)
        self.search.derive_candidate_vertices()  # derived from the restored candidates (older checkpoints lack it)
        self._resize_master_records()  # likewise, from the restored slot buffers (not in checkpoints)

    def _pairs(self, state, relief: float, relief_prev: float) -> None:
        bp = self.search
        if self.p_clear.size:
            CK.part_motion(self.part_slave_ptr, self.part_slave, self.slaves, state.x, bp.x_ref, self.part_shift,
                           self.part_spread)
        CK.pair_forces(self.slaves, state.x, state.v, state.dt, self.tris, *self._topology, bp.slot_ptr,
                       bp.slot_cand_ptr, bp.cand_tri, bp.cand_vtx, self.k_tri, self.k_node, self.friction,
                       self.tau_max or 0.0, self.area, relief, relief_prev, self.hist, self.p_near, self.p_tri, self.p_w,
                       self.p_f, self.p_fn, self.p_g, self.p_k, self.p_e, self.p_d, self.p_dw, self.k_at_node,
                       self.slave_part, bp.slot_part, self.part_shift, self.part_spread, self.p_clear, self.p_rel,
                       self.p_eval, CLEARANCE_MARGIN_SKINS * bp.skin, self.master_pos, self.m_node, self.m_val)
        n = bp.n_slots
        self.n_slot_steps += n
        self.n_slot_visits += int(np.count_nonzero(self.p_eval)) if self.p_clear.size else n

    def apply(self, model, state) -> None:
        if self.slaves.size == 0:
            return
        if self.search.update(state.x):
            self._relayout()
        relief_prev = self._relief
        relief = self._relief_at(state.t)
        if self._relief_time and state.step == 0:
            # every pair penetrating now starts with a zero normal spring
            self._pairs(state, 0.0, 0.0)
            self.hist[:, 3] = self.p_g < 0.0
            self.hist[:, 4] = self.p_g
            relief_prev = relief = 1.0
        self._relief = relief
        self._pairs(state, relief, relief_prev)
        energy, dissipation, work, n_active, pen, frac, grown = CK.scatter(
            self.slaves, self.node_slave, self.tri_size, self.part_slave_ptr, self.part_slave,
            *self._slot_lists(), self.part_master_ptr, self.m_node, self.m_val, self.p_near, self.p_tri, self.p_f,
            self.p_g, self.p_k, self.p_e, self.p_d, self.p_dw, state.force, self.row, self.row_used)
        if self.friction > 0.0:
            self._FD += dissipation
        self._WK += work
        self._changed = self._changed or grown > 0
        self._E = energy
        self._n_active = n_active
        self._pen = pen
        self._frac = frac
        if pen > self._pen_max:
            self._pen_max = pen
        if frac > self._frac_max:
            self._frac_max = frac

    def energies(self) -> dict[str, float]:
        return {"ALLCE": self._E, "ALLFD": self._FD, "ALLWK": self._WK}

    def record(self) -> dict:
        return {"active_pairs": self._n_active, "penetration": self._pen, "candidates": self.search.n_candidates,
                "builds": self.search.n_builds}

    def summary(self) -> dict:
        return {"max_penetration": self._pen_max, "max_penetration_fraction": self._frac_max,
                "broad_phase_builds": self.search.n_builds, "skin": self.skin_used,
                "increment_refreshes": self.n_refreshes,
                "narrow_phase_visits": self.n_slot_visits / self.n_slot_steps if self.n_slot_steps else 1.0}

    # -- diagnostics ----------------------------------------------------------------------------
    def initial_overlaps(self, model, x: np.ndarray | None = None) -> dict:
        """Overlaps in the configuration x (default: the reference one), before any step.

        Returns {"pairs": penetrating (slave node, other part) pairs, "max_penetration": mm,
        "max_penetration_fraction": of the master facet's mean edge, "parts": sorted indices of
        the parts that overlap another}. Binds the term if needed.
        """
        if not self._bound:
            self.bind(model)
        x = model.geometry.X if x is None else x
        if self.slaves.size == 0:
            return {"pairs": 0, "max_penetration": 0.0, "max_penetration_fraction": 0.0, "parts": []}
        skin = max(self.search.skin, INITIAL_OVERLAP_PROBE_EDGES * self.median_edge)
        probe = ParticleContact(penalty_scale=self.penalty_scale, skin=skin, pairs=self.pairs,
                                stiffness=self.stiffness, master_stiffness=self.master_stiffness)  # every slot
        probe.bind(model)
        state = _Probe(x)
        probe.apply(model, state)
        pp = probe.particle_pairs(model, state)
        parts = sorted(set(pp["part_a"].tolist()) | set(pp["part_b"].tolist()))
        return {"pairs": int(probe._n_active), "max_penetration": float(probe._pen),
                "max_penetration_fraction": float(probe._frac), "parts": parts}

    # -- results ---------------------------------------------------------------------------------
    def part_forces(self, model) -> np.ndarray:
        """(P, 3) contact force on each part at the last apply (sums to zero: momentum)."""
        f = np.zeros((model.n_nodes, 3))
        CK.scatter(self.slaves, self.node_slave, self.tri_size, self.part_slave_ptr, self.part_slave,
                   *self._slot_lists(), self.part_master_ptr, self.m_node, self.m_val, self.p_near, self.p_tri, self.p_f,
                   self.p_g, self.p_k, self.p_e, self.p_d, self.p_dw, f, np.zeros_like(self.row), self.row_used)
        out = np.zeros((len(model.parts), 3))
        np.add.at(out, model.topology.node_part, f)
        return out

    def _slot_owner(self) -> np.ndarray:
        """(n,) the slave index of each slot."""
        return self._slot_lists()[0]

    def particle_pairs(self, model, state) -> dict:
        """The touching pairs of parts at the last apply (the state it was applied to).

        Returns numpy arrays, one row per pair of parts with an active contact: ``part_a`` <
        ``part_b`` (int), ``force`` (rows, 3) the total contact force on part_a from part_b (N:
        both passes, normal + friction; part_b feels minus it), ``normal_force`` (rows,) the sum of
        the normal components along each pair's own contact normal (N), ``area`` (rows,) the
        contact area (mm^2): the reference tributary areas of the active slave nodes of both
        passes, halved (each side of the contact is counted once as slave).
        """
        if not self._bound:
            self.bind(model)
        active = np.flatnonzero(self.p_tri >= 0)
        owner = self._slot_owner()[active]
        ps = self.slave_part[owner]
        pm = self.search.slot_part[active]
        a, b = np.minimum(ps, pm), np.maximum(ps, pm)
        sign = np.where(ps == a, 1.0, -1.0)
        P = len(model.parts)
        key = a * P + b
        keys, inv = np.unique(key, return_inverse=True)
        rows = keys.size
        f = sign[:, None] * self.p_f[active]
        force = np.zeros((rows, 3))
        for d in range(3):  # in slot order, as np.add.at sums (the same bits, without its overhead)
            force[:, d] = np.bincount(inv, weights=f[:, d], minlength=rows)
        normal = np.bincount(inv, weights=self.p_fn[active], minlength=rows)
        area = 0.5 * np.bincount(inv, weights=self.area[owner], minlength=rows)
        return {"part_a": (keys // P).astype(np.int64), "part_b": (keys % P).astype(np.int64), "force": force,
                "normal_force": normal, "area": area}

    def overlap_volume(self, model, state) -> float:
        """Volume where particles interpenetrate (mm^3) at the last apply.

        V = 1/2 sum over the (slave node, other part) pairs with g < 0 of (-g) A_s: each slave
        node inside another part stands for the column of that part's material over its
        tributary area A_s (reference area), and the two passes count each overlap from both
        sides, hence the half. Second order in the mesh size and in depth / curvature radius
        (docs/contact.md has the check against two overlapping spheres' lens).
        """
        if self.p_g.size == 0:
            return 0.0
        depth = np.maximum(-self.p_g, 0.0)
        return float(0.5 * np.dot(depth, self.area[self._slot_owner()]))

    def row_springs(self) -> tuple[np.ndarray, np.ndarray]:
        """``penalty_springs`` without its copy: (slave nodes, the term's own ``row_used``), for a
        caller that adds them at once (``solver.contact_mass``, at every step); valid until the
        next ``apply``, never to be written."""
        np.multiply(self.row, ROW_SUM_HEADROOM, out=self.row_used)
        return self.slaves, self.row_used

    def spring_rows(self) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
        """What ``row_springs`` is made of, for a caller that forms it on its way
        (``solver.contact_mass.grow_masses``): (``node_slave``, model node -> slave index, -1 off
        the surface; the row sums of the last apply, by slave; ROW_SUM_HEADROOM; ``row_used``),
        the caller to set row_used = headroom * row (the scatter compares the next row sums with
        it)."""
        return self.node_slave, self.row, ROW_SUM_HEADROOM, self.row_used


def mass_penalty_increment(model) -> float:
    """The increment dt (s) of mass-based springs k = s m / dt^2: the mass-scaling target, or
    MASS_PENALTY_DT_SAFETY times the smallest reference element increment without one."""
    if model.masses.target_dt is not None:
        return float(model.masses.target_dt)
    return MASS_PENALTY_DT_SAFETY * float(model.element_stable_increments().min())


class _Probe:
    """The few state fields ``ParticleContact.apply`` reads, for a configuration at rest."""

    def __init__(self, x: np.ndarray):
        self.x = np.ascontiguousarray(x)
        self.v = np.zeros_like(self.x)
        self.dt = 0.0
        self.t = 0.0
        self.step = 0
        self.force = np.zeros_like(self.x)


def _edge_neighbours(tri_local: np.ndarray) -> np.ndarray:
    """(k, 3) the facet across edge (v0 v1), (v1 v2), (v2 v0) of each facet; -1 on an open edge."""
    k = tri_local.shape[0]
    nbr = np.full((k, 3), -1, dtype=np.int64)
    if k == 0:
        return nbr
    a = tri_local[:, [0, 1, 2]].ravel()
    b = tri_local[:, [1, 2, 0]].ravel()
    key = np.minimum(a, b) * (int(tri_local.max()) + 1) + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    same = np.flatnonzero(ks[1:] == ks[:-1])
    for i in same:  # closed manifold surfaces: each edge is shared by exactly two facets
        e1, e2 = order[i], order[i + 1]
        nbr[e1 // 3, e1 % 3] = e2 // 3
        nbr[e2 // 3, e2 % 3] = e1 // 3
    return nbr


def part_members(slave_part: np.ndarray, n_parts: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR part -> its slave indices, in increasing order (``CK.part_motion``, ``CK.scatter``)."""
    ptr = np.zeros(n_parts + 1, dtype=np.int64)
    np.cumsum(np.bincount(slave_part, minlength=n_parts), out=ptr[1:])
    return ptr, np.ascontiguousarray(np.argsort(slave_part, kind="stable"), dtype=np.int64)


def _vertex_triangles(tri_local: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR node (slave index) -> facets around it."""
    flat = tri_local.ravel()
    order = np.argsort(flat, kind="stable")
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(flat, minlength=n), out=ptr[1:])
    return ptr, np.ascontiguousarray(order // 3, dtype=np.int64)
