"""Rigid planar walls: penalty contact of surface nodes, prescribed motion, reaction forces.

Penalty stiffness of a surface node a (LS-DYNA-style, from the elements under it)::

    k_a = penalty_scale * sum_{t in triangles at a} K_e A_t^2 / (3 V_e)

K_e the bulk modulus and V_e the volume of the triangle's element, A_t its area. With
``stiffness="mass"`` instead k_a = s m_a / dt^2 (mpfem.contact.penalty: m_a the node's scaled mass,
dt the mass-scaling target, s = penalty_scale, default 0.1). The spring
bounds the stable increment (``Model.penalty_stable_increment``): a node oscillates at
omega^2 = (2/dt_e)^2 + k_a/m_a under its elements and its spring together. A wall (plane or
cylinder) hands the solver the springs of the nodes that have come within
``WALL_SPRING_REACH_EDGES`` median surface edges of it (or behind it) since the run began, not
of every surface node it could touch: a node deep in a packing never meets the wall, and its
spring, summed with the springs of the other walls and of particle contact, would cut the
increment for nothing. The set only grows; the solver recomputes the increment when it grew
(``springs_changed``), before the step in which the new nodes may reach the wall (they are a
median edge away, and no node moves a fraction of that per increment in a quasi-static run; a
moving plane moves at most WALL_TRAVEL_FRACTION of an element altitude).

Motion: fixed; ``velocity`` (mm/s, constant); or ``displacement`` = total (mm) along a unit
direction with an amplitude over the run: "smooth" s(t) = 10 r^3 - 15 r^4 + 6 r^5, r = t/T
(zero velocity and acceleration at both ends, the Abaqus smooth step) or "linear".
Work done by a wall on the body (ALLWK) is integrated with the trapezoidal rule over the wall's
displacement increments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpfem.amplitude import amplitude_peak_rate, amplitude_value
from mpfem.contact import _kernels as contact_kernels
from mpfem.contact import _wall_kernels as wall_kernels
from mpfem.contact.penalty import DEFAULT_MASS_PENALTY_SCALE, STIFFNESS_KINDS, mass_penalty_increment
from mpfem.contact.term_state import CheckpointedTerm
from mpfem.errors import InputError
from mpfem.mesh.core import shortest_altitudes, triangle_areas

#: Default penalty scale of walls, chosen by measurement on the Hertz platen test (contact mesh
#: 0.015 mm, a/R 0.15-0.25): scale 3 -> largest force error 1.6 %, 10 -> 3.4 %, 30 -> 4.1 %.
#: Stiffer springs add less compliance but make the force jump as each ring of surface nodes
#: comes into contact, and they shorten the stable increment (dt ~ 1/sqrt(scale) at the
#: contact nodes). Penetration under a uniform pressure p is about p h / (3 K) per node.
#: This is a rigid tool's scale; a wall that stands for the mirror image of particles (a
#: symmetry plane, the walls of a compaction cell) takes MIRROR_WALL_SCALE_FACTOR times the
#: particle contact's scale instead.
DEFAULT_WALL_PENALTY_SCALE = 3.0

#: A plane wall at penalty scale MIRROR_WALL_SCALE_FACTOR * f meets a surface node with the spring
#: that particle contact at scale f gives it against its own mirror image (the wall as a symmetry
#: plane, e.g. the walls of a compaction cell). At an overlap d of a face and its mirror image the
#: two passes push each node with k_s d as slave and, as master, with the springs of the mirror's
#: nodes that land on its facets (k_s d more on average: a closed surface has two facets per
#: node), 2 k_s d in all, k_s = f K A_t^2 / V_e. The wall meets the node at d / 2 with
#: k_a = f_w sum_t K A_t^2 / (3 V_e) = 2 (f_w / f) k_s (six facets around a node on average), so
#: k_a d / 2 = 2 k_s d needs f_w = 2 f (docs/contact.md "Walls as mirrors";
#: tests/compaction/test_periodic_wall_agreement.py checks it on a flat face).
MIRROR_WALL_SCALE_FACTOR = 2.0

#: A wall's springs enter the stable increment once their node is within this many median
#: surface edges of the plane (module docstring): far enough that no node crosses it in one
#: increment, near enough that only the particles next to the wall count.
WALL_SPRING_REACH_EDGES = 1.0

#: Walls that share a ``NodeMotion`` (the six walls of a compaction cell) loop only over the nodes
#: within the reach plus this many median surface edges of them, listed at a refresh; the list
#: is refreshed when the nodes may have moved (relative to the wall) half that band since.
WALL_NEAR_BAND_EDGES = 1.0

#: A moving wall may advance at most this fraction of the smallest surface-element altitude per
#: increment: a wall that crosses much of an element in one step engages its penalty a step late
#: and loses energy (an impact at 0.8 c_d lost 10 % at the element limit). Quasi-static walls
#: (< 1 % of c_d) are never limited by it.
WALL_TRAVEL_FRACTION = 0.2


@dataclass
class WallMotion:
    """Prescribed wall motion. ``displacement(t)`` in mm (3,)."""

    velocity: np.ndarray | None = None
    direction: np.ndarray | None = None
    total: float = 0.0
    amplitude: str = "smooth"
    duration: float = 1.0

    def peak_velocity(self) -> np.ndarray:
        """Largest velocity vector of the motion (mm/s)."""
        if self.velocity is not None:
            return np.asarray(self.velocity, dtype=np.float64)
        if self.direction is None:
            return np.zeros(3)
        return self.direction * (amplitude_peak_rate(self.amplitude) * self.total / self.duration)

    def displacement(self, t: float) -> np.ndarray:
        if self.velocity is not None:
            return self.velocity * t
        if self.direction is None:
            return np.zeros(3)
        return self.direction * (self.total * amplitude_value(self.amplitude, t / self.duration))


def surface_penalty(model, penalty_scale: float, parts=None, region=None) -> tuple[np.ndarray, np.ndarray]:
    """Surface nodes (of ``parts``, default all; inside the reference-configuration box
    ``region`` = (min xyz, max xyz) if given) and their penalty stiffness (N/mm),
    k_a = penalty_scale * sum_t K_e A_t^2 / (3 V_e) over the triangles at a."""
    tris, owner, tri_part = model.surface_triangles, model.surface_owner, model.surface_part
    if parts is not None:
        keep = np.isin(tri_part, [model.part_index(p) for p in parts])
        tris, owner = tris[keep], owner[keep]
    X = model.geometry.X
    area = triangle_areas(X, tris)
    k_tri = model.bulk_modulus_of_elements(owner) * area**2 / model.geometry.volume0[owner] / 3.0
    nodes, inverse = np.unique(tris, return_inverse=True)
    k = np.bincount(inverse.ravel(), weights=np.repeat(k_tri, 3), minlength=nodes.size)
    if region is not None:
        lo, hi = (np.asarray(c, dtype=np.float64) for c in region)
        inside = np.all((X[nodes] >= lo) & (X[nodes] <= hi), axis=1)
        nodes, k = nodes[inside], k[inside]
    return np.ascontiguousarray(nodes, dtype=np.int64), np.ascontiguousarray(penalty_scale * k)


def median_surface_edge(model, nodes=None) -> float:
    """Median edge (mm) of the surface triangles at ``nodes`` (all of them for None; 0 without any)."""
    tris = model.surface_triangles
    if nodes is not None:
        tris = tris[np.isin(tris, nodes).any(axis=1)]
    if tris.size == 0:
        return 0.0
    X = model.geometry.X
    edges = np.linalg.norm(X[tris[:, [1, 2, 0]]] - X[tris], axis=2)
    return float(np.median(edges))


def shear_cap(model, nodes, tau_max: float | None) -> np.ndarray:
    """Shear cap per node (N): tau_max (MPa) times the node's tributary surface area (mm^2, a
    third of the areas of its surface triangles); inf without a cap."""
    if tau_max is None:
        return np.full(nodes.size, math.inf)
    tris = model.surface_triangles
    area = triangle_areas(model.geometry.X, tris)
    tributary = np.bincount(tris.ravel(), weights=np.repeat(area / 3.0, 3), minlength=model.geometry.X.shape[0])
    return np.ascontiguousarray(tau_max * tributary[nodes])


def _check_friction(field: str, friction: float, tau_max: float | None) -> None:
    if not friction >= 0:
        raise InputError(f"{field}.friction", f"must be >= 0, got {friction}")
    if tau_max is not None and not tau_max > 0:
        raise InputError(f"{field}.tau_max", f"must be > 0 (MPa), got {tau_max}", "leave it out for no cap")


class _NodeSprings:
    """A term whose springs are one per node: ``self.nodes`` with stiffness ``self.k`` (set by bind)."""

    def stable_dt(self, model) -> float:
        return model.penalty_stable_increment(self.nodes, self.k)

    def penalty_springs(self, model) -> tuple[np.ndarray, np.ndarray]:
        """(nodes, k): the spring each node may carry, which the solver sums over all terms."""
        return self.nodes, self.k


class _ReachSprings(_NodeSprings):
    """A wall whose springs count in the increment once their node came within reach of it
    (module docstring): ``near`` (bool per node) and ``_grown`` are checkpointed state."""

    #: the springs change only when ``springs_changed()`` says so (the solver's
    #: ``penalty_increment`` keeps their sum between refreshes)
    springs_change_reported = True

    def _start_reach(self, model, gap0: np.ndarray) -> None:
        """At bind: the reach (mm) and the nodes within it, or behind the wall, at gaps ``gap0``."""
        self.reach = WALL_SPRING_REACH_EDGES * median_surface_edge(model, self.nodes)
        self.near = gap0 <= self.reach
        self._within = np.zeros(self.nodes.size, dtype=bool)
        self._grown = True
        self._springs = None  # penalty_springs' k, made again when the reach set grew
        self._every = np.arange(self.nodes.size, dtype=np.int64)
        self._looped = self._every  # the nodes (indices into ``nodes``) the last apply looped over

    def stable_dt(self, model) -> float:
        return model.penalty_stable_increment(*self.penalty_springs(model))

    def penalty_springs(self, model) -> tuple[np.ndarray, np.ndarray]:
        """(nodes, k): every node of the wall, with the springs of the nodes not yet within reach
        of the wall set to zero (kept between calls until the reach set grows; do not write to it)."""
        if self._springs is None:
            self._springs = np.where(self.near, self.k, 0.0)
        return self.nodes, self._springs

    def add_skin_springs(self, skin: float, k_row: np.ndarray, k_wall: np.ndarray) -> None:
        """k_row and k_wall (N/mm per model node) += the springs of ``penalty_springs`` on the
        nodes whose gap of the last apply is below ``skin`` (mm), for ``solver.contact_mass``.
        With a skin within the reach only the nodes that apply looped over are visited: a node
        left out has a gap above the reach (``RigidWall._candidates``), so the sums are those of
        the loop over every node."""
        motion = getattr(self, "_motion", None)
        if motion is not None and motion._group is not None and motion._group.add_skin_springs(self, skin, k_row, k_wall):
            return  # with the walls after it in its group, in one call
        looped = self._looped if skin <= self.reach else self._every
        wall_kernels.add_skin_springs(looped, self.nodes, self.penalty_springs(None)[1], self.gap, float(skin),
                                      k_row, k_wall)

    def restore_state(self, saved: dict) -> None:
        super().restore_state(saved)
        self._springs = None  # the reach set came from the checkpoint

    def springs_changed(self) -> bool:
        """True (once) when more nodes came within reach of the wall: the solver then recomputes
        the increment before the next step."""
        grown, self._grown = self._grown, False
        return bool(grown)

    def _track_reach(self) -> None:
        """Add the nodes whose gap (of this apply) lies within reach to the counted set."""
        np.less_equal(self.gap, self.reach, out=self._within)
        if np.any(self._within > self.near):
            self.near |= self._within
            self._grown = True
            self._springs = None


class NodeMotion:
    """The largest displacement (mm) of a set of nodes since a reference configuration, one pass
    over the nodes per increment for all the walls that share it (walls that see the same nodes:
    the six walls of a compaction cell), so that each wall loops only over the nodes near it.

    ``epoch`` counts the references; a wall whose list is older than the reference lists its
    near nodes again. Rebuilt with the walls (not checkpointed: a resumed run starts a new
    reference, and the walls then list their nodes again, which changes no force).

    The frictionless walls that share it are evaluated together (``_WallGroup``: one kernel
    call per increment, when the first of them applies): they must be applied one after
    another, each once per increment, in the order they were bound, as the Simulation applies
    the consecutive walls of a compaction cell."""

    def __init__(self):
        self.nodes: np.ndarray | None = None
        self.x_ref: np.ndarray | None = None
        self.epoch = 0
        self._at = None  # (step, t) of the cached displacement
        self._moved = 0.0
        self._reset_at = None
        self.walls: list = []  # the frictionless walls that share it, in the order they were bound
        self._group: _WallGroup | None = None  # their joint evaluation, made at the first apply

    def join(self, wall) -> None:
        """Evaluate ``wall`` with the others that share this tracker (a wall bound again keeps its place)."""
        if not any(w is wall for w in self.walls):
            self.walls.append(wall)
        self._group = None

    def apply(self, wall, state) -> None:
        """``wall.apply`` for a wall that joined: its forces, with those of the walls after it
        when it is the first (``_WallGroup``)."""
        if self._group is None:
            self._group = _WallGroup(self)
        self._group.apply(wall, state)

    def attach(self, nodes: np.ndarray) -> bool:
        """Share the tracker over ``nodes``: True if they are the node set it follows (or the first)."""
        if self.nodes is None:
            self.nodes = nodes
            return True
        return self.nodes.shape == nodes.shape and bool(np.array_equal(self.nodes, nodes))

    def moved(self, state) -> float:
        """Largest |x_a - x_ref_a| (mm) over the nodes at ``state`` (computed once per increment)."""
        key = (state.step, state.t)
        if self._at != key:
            self._moved = math.sqrt(contact_kernels.max_displacement2(self.nodes, state.x, self.x_ref))
            self._at = key
        return self._moved

    def reset(self, state) -> None:
        """A new reference: the nodes' positions at ``state`` (once per increment)."""
        key = (state.step, state.t)
        if self._reset_at == key:
            return
        self.x_ref = np.ascontiguousarray(state.x[self.nodes])
        self.epoch += 1
        self._reset_at = self._at = key
        self._moved = 0.0


class _WallGroup:
    """The frictionless walls that share a ``NodeMotion``, evaluated in one kernel call
    (``_wall_kernels.walls_frictionless``) when the first of them applies: each wall's plane,
    candidate list and bookkeeping as its own apply makes them, the forces added wall after wall
    in the same order, so every force, reaction, energy, gap and reach set has the bits of the
    walls applied one by one. The others' applies that follow in the same increment (step, t)
    take their results; a wall applied again, or in an increment the first has not evaluated,
    is evaluated alone.

    The walls' ``gap`` and ``near`` become rows of the group's (W, n) arrays (views: a
    checkpoint restores into them; a restore that replaces them makes the group again)."""

    def __init__(self, motion: NodeMotion):
        walls = self.walls = list(motion.walls)
        self.motion = motion
        self.gap = np.stack([w.gap for w in walls])
        self.near = np.stack([w.near for w in walls])
        for j, w in enumerate(walls):
            w.gap, w.near, w._slot = self.gap[j], self.near[j], j
        self.k = np.stack([w.k for w in walls])
        self.point0 = np.stack([w.point0 for w in walls])
        self.disp = np.zeros((len(walls), 3))  # the walls' displacements (mm) at this increment
        self.normal = np.stack([w.normal for w in walls])
        self.reach = np.array([w.reach for w in walls])
        self.out = np.zeros((len(walls), 6))
        self.every = np.arange(len(walls), dtype=np.int64)
        self._pending = [None] * len(walls)  # (step, t) evaluated with the first wall, not yet applied
        self._evaluated = None  # (step, t) of the last evaluation of every wall
        self._skin_pending = [None] * len(walls)  # as _pending, for add_skin_springs
        self._skin_done = None
        self._lists: list = [None] * len(walls)  # the candidate lists of ``_cand``
        self._cand = self._ptr = None

    def apply(self, wall, state) -> None:
        j, key = wall._slot, (state.step, state.t)
        if self._pending[j] == key:
            self._pending[j] = None
            return
        if j == 0 and self._evaluated != key:
            self._evaluate(self.every, state)
            self._pending[1:] = [key] * (len(self.walls) - 1)
            self._evaluated = key
        else:
            self._evaluate(np.array([j], dtype=np.int64), state)

    def add_skin_springs(self, wall, skin: float, k_row: np.ndarray, k_wall: np.ndarray) -> bool:
        """``wall.add_skin_springs``: True when done here (the first wall adds every wall's springs
        in one call, ``walls_skin_springs``, while each wall's looped nodes are those of the last
        joint evaluation and the skin is within every reach; the others' calls that follow with
        the same arrays take it as done); False: the wall adds its own."""
        j, key = wall._slot, (self._evaluated, id(k_row), id(k_wall), skin)
        if self._skin_pending[j] == key:
            self._skin_pending[j] = None
            return True
        if j != 0 or self._skin_done == key or not all(
                w._looped is c and skin <= w.reach for w, c in zip(self.walls, self._lists)):
            return False
        wall_kernels.walls_skin_springs(self._cand, self._ptr, self.walls[0].nodes, self.k, self.near, self.gap,
                                        float(skin), k_row, k_wall)
        self._skin_pending[1:] = [key] * (len(self.walls) - 1)
        self._skin_done = key
        return True

    def _evaluate(self, which: np.ndarray, state) -> None:
        walls, t = self.walls, state.t
        disps, lists = [], []
        for j in which.tolist():
            w = walls[j]
            disp = None
            if w._fixed:
                q = w._point_floats
            else:
                disp = w.motion.displacement(t)
                if disp is not w._disp_prev or w._point_now is None:  # else: the plane of the last apply
                    self.disp[j] = disp
                    d = disp.tolist()
                    w._point_now = (w._point0_floats[0] + d[0], w._point0_floats[1] + d[1],
                                    w._point0_floats[2] + d[2])
                q = w._point_now
            disps.append(disp)
            lists.append(w._candidates(state, q))
        if which.size == len(walls):
            if any(a is not b for a, b in zip(lists, self._lists)):
                self._cand = np.concatenate(lists)
                self._ptr = np.cumsum([0] + [c.size for c in lists])
                self._lists = lists
            cand, ptr = self._cand, self._ptr
        else:
            cand, ptr = lists[0], np.array([0, lists[0].size])
        wall_kernels.walls_frictionless(cand, ptr, which, walls[0].nodes, state.x, self.point0, self.disp, self.normal,
                                        self.k, self.reach, state.force, self.gap, self.near, self.out)
        rows = self.out.tolist()
        for j, disp, looped in zip(which.tolist(), disps, lists):
            w = walls[j]
            w._looped = looped
            w._finish(disp, *rows[j])


class RigidWall(_ReachSprings, CheckpointedTerm):
    """A rigid plane that pushes surface nodes by penalty; see the module docstring.

    ``region`` (optional) = (min xyz, max xyz): only surface nodes whose reference position lies
    in this box see the wall, e.g. a flat punch of finite width. ``friction`` mu (Coulomb, elastic
    stick, ``_wall_kernels``) with the optional shear cap ``tau_max`` (MPa) of particle contact;
    the slip dissipation goes to ALLFD.

    ``node_motion`` (a ``NodeMotion`` shared by walls that see the same nodes): a frictionless
    wall then loops only over the nodes within its reach plus ``WALL_NEAR_BAND_EDGES`` median
    surface edges, listed at a refresh (all nodes that step) and listed again when the nodes
    may have moved half that band relative to the wall; the forces, reaction, energy and reach
    set are those of the loop over every node (the nodes left out have gaps above the reach),
    only ``gap`` of the nodes left out keeps its value of the last refresh."""

    #: what the history files this term under (``history["walls"][name]``)
    kind = "wall"
    CHECKPOINT_STATE = ("_work", "_E", "_FD", "_reaction", "_disp_prev", "_gap_min", "gap", "ft", "x_prev",
                        "near", "_grown")

    def __init__(self, name: str, point, normal, motion: WallMotion | None = None, friction: float = 0.0,
                 penalty_scale: float | None = None, parts: list[str] | None = None,
                 region=None, tau_max: float | None = None, stiffness: str = "geometric",
                 node_motion: NodeMotion | None = None):
        field = f"wall.{name}"
        if stiffness not in STIFFNESS_KINDS:
            raise InputError(f"{field}.stiffness", f"must be one of {STIFFNESS_KINDS}, got {stiffness!r}",
                             '"geometric" (k = f K A^2 / 3V) or "mass" (k = s m / dt^2)')
        if penalty_scale is None:
            penalty_scale = DEFAULT_MASS_PENALTY_SCALE if stiffness == "mass" else DEFAULT_WALL_PENALTY_SCALE
        self.stiffness = stiffness
        #: mass-based springs spend the solver's dt_safety margin (penalty_increment)
        self.stiffness_margin = stiffness == "mass"
        self.name = name
        self.point0 = np.asarray(point, dtype=np.float64).reshape(3)
        normal = np.asarray(normal, dtype=np.float64).reshape(3)
        length = float(np.linalg.norm(normal))
        if not length > 0 or not math.isfinite(length):
            raise InputError(f"{field}.normal", "has zero length", "give a vector pointing into the material")
        self.normal = normal / length
        _check_friction(field, friction, tau_max)
        if not penalty_scale > 0:
            raise InputError(f"{field}.penalty_scale", f"must be > 0, got {penalty_scale}")
        self.motion = motion or WallMotion()
        self.friction = float(friction)
        self.tau_max = None if tau_max is None else float(tau_max)
        self.penalty_scale = float(penalty_scale)
        self.parts = parts
        self.region = region
        self._work = self._E = self._FD = 0.0
        self._reaction = np.zeros(3)
        self._disp_prev = np.zeros(3)
        self._gap_min = math.inf
        self.node_motion = node_motion

    # -- Term protocol ----------------------------------------------------------------------
    def bind(self, model) -> None:
        self.nodes, self.k = surface_penalty(model, self.penalty_scale, self.parts, self.region)
        if self.stiffness == "mass":
            self.k = np.ascontiguousarray(self.penalty_scale * model.masses.mass[self.nodes]
                                          / mass_penalty_increment(model) ** 2)
        self.gap = np.zeros(self.nodes.size)
        if self.friction > 0:
            self.ft = np.zeros((self.nodes.size, 3))
            self.x_prev = np.ascontiguousarray(model.geometry.X[self.nodes])
            self.cap = shear_cap(model, self.nodes, self.tau_max)
        self._start_reach(model, (model.geometry.X[self.nodes] - self.point0) @ self.normal)
        self._normal_floats = tuple(float(c) for c in self.normal)
        self._point0_floats = tuple(float(c) for c in self.point0)
        m = self.motion
        #: a wall that never moves: its plane's point (the sums point0 + 0 of a moving wall) is kept
        self._fixed = isinstance(m, WallMotion) and m.velocity is None and m.direction is None
        self._point_floats = tuple(float(c) for c in self.point0 + m.displacement(0.0)) if self._fixed else None
        self._point_now = None  # a moving wall's plane point at its last apply in a _WallGroup (floats)
        self._near_nodes = self._every
        shared = self.node_motion is not None and self.friction == 0 and self.node_motion.attach(self.nodes)
        self._motion = self.node_motion if shared else None
        if shared:
            self.node_motion.join(self)
        self._band = WALL_NEAR_BAND_EDGES * self.reach / WALL_SPRING_REACH_EDGES
        self._listed = (-1, 0.0, (0.0, 0.0, 0.0))  # (epoch, displacement then, wall point then)
        self._relist = False

    def increment_bound(self, model) -> float:
        """Largest increment (s) at which the wall advances at most WALL_TRAVEL_FRACTION of the
        smallest altitude of the surface elements it sees (math.inf for a fixed wall)."""
        peak = getattr(self.motion, "peak_velocity", None)
        speed = abs(float(np.dot(peak(), self.normal))) if peak is not None else 0.0
        if speed == 0.0 or self.nodes.size == 0:
            return math.inf
        owners = model.surface_owner[np.isin(model.surface_triangles, self.nodes).any(axis=1)]
        geo = model.geometry
        altitude = float(np.min(shortest_altitudes(geo.X, geo.tets[owners], geo.volume0[owners])))
        return WALL_TRAVEL_FRACTION * altitude / speed

    def position(self, t: float) -> np.ndarray:
        return self.point0 + self.motion.displacement(t)

    def _candidates(self, state, p: tuple) -> np.ndarray:
        """The nodes (indices into ``nodes``) this apply loops over: those listed near the wall
        while the list holds, i.e. while the nodes' displacement since the reference (now and
        at the listing) plus the wall's own travel since the listing stays within half the band
        (a node left out had a gap above reach + band, so it is still beyond the reach); every
        node otherwise (a new list is made from this apply's gaps). For a wall sharing a
        ``NodeMotion`` (``_WallGroup``); the others loop over every node."""
        motion = self._motion
        epoch, moved_then, p_then = self._listed
        if epoch == motion.epoch:
            nx, ny, nz = self._normal_floats
            travel = abs((p[0] - p_then[0]) * nx + (p[1] - p_then[1]) * ny + (p[2] - p_then[2]) * nz)
            if motion.moved(state) + moved_then + travel <= 0.5 * self._band:
                return self._near_nodes
            motion.reset(state)  # this wall's list ran out: a new reference for every wall sharing it
        elif motion.x_ref is None:
            motion.reset(state)
        self._listed = (motion.epoch, motion.moved(state), p)
        self._relist = True
        return self._every

    def apply(self, model, state) -> None:
        if self._motion is not None:  # with the walls that share its NodeMotion, in one kernel call
            self._motion.apply(self, state)
            return
        disp = self.motion.displacement(state.t)
        p = self.point0 + disp
        n = self.normal
        grown = 0
        if self.friction > 0:
            dp = disp - self._disp_prev
            rx, ry, rz, energy, dissipated, gmin = wall_kernels.wall_coulomb(
                self.nodes, state.x, self.x_prev, dp[0], dp[1], dp[2], p[0], p[1], p[2], n[0], n[1], n[2],
                self.k, self.friction, self.cap, self.ft, state.force, self.gap)
            self._FD += dissipated
            self._track_reach()
        else:  # the reach is tracked in the kernel; the plane's point in floats (the same sums)
            nx, ny, nz = self._normal_floats
            rx, ry, rz, energy, gmin, grown = wall_kernels.wall_frictionless(
                self._every, self.nodes, state.x, float(p[0]), float(p[1]), float(p[2]), nx, ny, nz,
                self.k, state.force, self.gap, self.near, self.reach)
        self._finish(disp, rx, ry, rz, energy, gmin, grown)

    def _finish(self, disp, rx: float, ry: float, rz: float, energy: float, gmin: float, grown: float) -> None:
        """After the kernel: the reach set, the near list (when due), the reaction, the work over
        the wall's displacement ``disp`` since the last apply (mm; None for a wall that never
        moves), the energy and the deepest gap."""
        if grown > 0:
            self._grown = True
            self._springs = None
        if self._relist:  # the nodes near the wall, from this apply's gaps of every node
            self._near_nodes = np.flatnonzero(self.gap <= self.reach + self._band)
            self._relist = False
        reaction = np.array((rx, ry, rz))
        # work on the body: force on the body is -reaction; trapezoid over the wall increment (a
        # wall that has not moved since the last apply does no work: skipped, the same sum)
        if disp is not None and disp is not self._disp_prev:  # the same array: the same displacement
            if disp.tolist() != self._disp_prev.tolist():
                step = disp - self._disp_prev
                self._work += float(np.dot(-0.5 * (self._reaction + reaction), step))
            self._disp_prev = disp
        self._reaction = reaction
        self._E = energy
        self._gap_min = min(self._gap_min, gmin)

    def restore_state(self, saved: dict) -> None:
        self._disp_prev = np.array(self._disp_prev)  # a motion's read-only array: restored into a copy
        super().restore_state(saved)
        self._point_now = None
        if self._motion is not None:  # the walls' rows are made again from the restored arrays
            self._motion._group = None

    def energies(self) -> dict[str, float]:
        return {"ALLWK": self._work, "ALLCE": self._E, "ALLFD": self._FD}

    def record(self) -> dict:
        return {"position": self.point0 + self._disp_prev, "displacement": self._disp_prev.copy(),
                "force": self._reaction.copy()}

    def summary(self) -> dict:
        return {"max_penetration": max(0.0, -self._gap_min) if math.isfinite(self._gap_min) else 0.0}

    @property
    def reaction(self) -> np.ndarray:
        """Force (N, (3,)) of the body on the wall at the last ``apply``."""
        return self._reaction

    def current_penetration(self) -> float:
        return float(max(0.0, -self.gap.min())) if self.gap.size else 0.0


class CylinderWall(_ReachSprings, CheckpointedTerm):
    """A rigid circular cylinder: a die with the material inside (``side="inside"``) or a
    mandrel with the material outside (``side="outside"``), frictionless or with Coulomb wall
    friction ``friction`` (elastic stick, optional shear cap ``tau_max`` MPa; the law of
    ``_wall_kernels``; slip dissipation in ALLFD).

    The radius follows ``radius0 + radial_motion.displacement(t)[0]`` (mm); the axis is fixed.
    History: ``radius`` (mm), ``radial_force`` (N, sum of the normal contact forces),
    ``axial_force`` (N, the friction force of the body on the wall along the axis), and
    ``pressure`` (MPa) = radial_force / (2 pi r height) when ``height`` (mm) is given.
    ``band_pressure(lo, hi)``: the wall pressure over the band lo <= axial coordinate <= hi.
    Work on the body: ALLWK += radial_force * d(radius) * side (trapezoidal rule).
    """

    SIDES = {"outside": 1.0, "inside": -1.0}
    kind = "cylinder"
    CHECKPOINT_STATE = ("_work", "_E", "_FD", "_force", "_axial", "_radius_prev", "_gap_min", "gap", "fn",
                        "ft", "x_prev", "near", "_grown")

    def __init__(self, name: str, point, axis, radius: float, side: str = "inside",
                 radial_motion: WallMotion | None = None, penalty_scale: float = DEFAULT_WALL_PENALTY_SCALE,
                 height: float | None = None, parts: list[str] | None = None, friction: float = 0.0,
                 tau_max: float | None = None):
        field = f"cylinder.{name}"
        if side not in self.SIDES:
            raise InputError(f"{field}.side", f"unknown side {side!r}", "use 'inside' (die) or 'outside' (mandrel)")
        axis = np.asarray(axis, dtype=np.float64).reshape(3)
        if not np.linalg.norm(axis) > 0:
            raise InputError(f"{field}.axis", "has zero length")
        if not radius > 0:
            raise InputError(f"{field}.radius", f"must be positive (mm), got {radius}")
        if not penalty_scale > 0:
            raise InputError(f"{field}.penalty_scale", f"must be > 0, got {penalty_scale}")
        _check_friction(field, friction, tau_max)
        self.name = name
        self.point = np.asarray(point, dtype=np.float64).reshape(3)
        self.axis = axis / np.linalg.norm(axis)
        self.radius0 = float(radius)
        self.side = self.SIDES[side]
        self.motion = radial_motion or WallMotion()
        self.penalty_scale = float(penalty_scale)
        self.height = height
        self.parts = parts
        self.friction = float(friction)
        self.tau_max = None if tau_max is None else float(tau_max)
        self._work = self._E = self._FD = 0.0
        self._force = self._axial = 0.0
        self._radius_prev = self.radius0
        self._gap_min = math.inf
        self._x = None

    def bind(self, model) -> None:
        self.nodes, self.k = surface_penalty(model, self.penalty_scale, self.parts)
        self.gap = np.zeros(self.nodes.size)
        self.fn = np.zeros(self.nodes.size)
        self.ft = np.zeros((self.nodes.size, 3))
        self.x_prev = np.ascontiguousarray(model.geometry.X[self.nodes])
        self.cap = shear_cap(model, self.nodes, self.tau_max)
        d = model.geometry.X[self.nodes] - self.point
        rho = np.linalg.norm(d - np.outer(d @ self.axis, self.axis), axis=1)
        self._start_reach(model, self.side * (rho - self.radius0))

    def radius(self, t: float) -> float:
        return self.radius0 + float(self.motion.displacement(t)[0])

    def apply(self, model, state) -> None:
        r = self.radius(state.t)
        o, e = self.point, self.axis
        total, axial, energy, dissipated, gmin = wall_kernels.cylinder_contact(
            self.nodes, state.x, self.x_prev, o[0], o[1], o[2], e[0], e[1], e[2], r, self.side, self.k,
            self.friction, self.cap, self.ft, state.force, self.gap, self.fn)
        self._track_reach()
        self._work += 0.5 * (self._force + total) * (r - self._radius_prev) * self.side
        self._force = total
        self._axial = axial
        self._FD += dissipated
        self._radius_prev = r
        self._E = energy
        self._gap_min = min(self._gap_min, gmin)
        self._x = state.x

    def band_pressure(self, lo: float, hi: float) -> float:
        """Mean wall pressure (MPa) on the band lo <= (x - point) . axis <= hi (mm) at the last
        ``apply``: the normal forces of the nodes in the band over the band's area 2 pi r (hi - lo)."""
        if self._x is None or not hi > lo:
            return 0.0
        s = (self._x[self.nodes] - self.point) @ self.axis
        inside = (s >= lo) & (s <= hi)
        return float(self.fn[inside].sum()) / (2.0 * math.pi * self._radius_prev * (hi - lo))

    def energies(self) -> dict[str, float]:
        return {"ALLWK": self._work, "ALLCE": self._E, "ALLFD": self._FD}

    def record(self) -> dict:
        rec = {"radius": self._radius_prev, "radial_force": self._force, "axial_force": self._axial}
        if self.height:
            rec["pressure"] = self._force / (2.0 * math.pi * self._radius_prev * self.height)
        return rec

    def summary(self) -> dict:
        return {"max_penetration": max(0.0, -self._gap_min) if math.isfinite(self._gap_min) else 0.0}

    def current_penetration(self) -> float:
        return float(max(0.0, -self.gap.min())) if self.gap.size else 0.0


#: Nodes within this fraction of the mesh's bounding-box diagonal from a symmetry plane are tied.
SYMMETRY_TOLERANCE = 1e-9


class SymmetryPlane(_NodeSprings, CheckpointedTerm):
    """A fixed symmetry plane: the surface nodes lying on it at the start stay on it (bilateral
    penalty tie, frictionless in the plane). History: ``force`` (N), the reaction on the plane."""

    kind = "symmetry"
    CHECKPOINT_STATE = ("_E", "_reaction")

    def __init__(self, name: str, point, normal, penalty_scale: float = DEFAULT_WALL_PENALTY_SCALE,
                 parts: list[str] | None = None):
        normal = np.asarray(normal, dtype=np.float64).reshape(3)
        if not np.linalg.norm(normal) > 0:
            raise InputError(f"symmetry.{name}.normal", "has zero length")
        self.name = name
        self.point = np.asarray(point, dtype=np.float64).reshape(3)
        self.normal = normal / np.linalg.norm(normal)
        self.penalty_scale = float(penalty_scale)
        self.parts = parts
        self._E = 0.0
        self._reaction = np.zeros(3)

    def bind(self, model) -> None:
        nodes, k = surface_penalty(model, self.penalty_scale, self.parts)
        tol = SYMMETRY_TOLERANCE * float(np.linalg.norm(np.ptp(model.geometry.X, axis=0)))
        on = np.abs((model.geometry.X[nodes] - self.point) @ self.normal) <= tol
        if not np.any(on):
            raise InputError(f"symmetry.{self.name}", "no surface node lies on the plane",
                             "place the plane on a flat face of the mesh")
        self.nodes, self.k = np.ascontiguousarray(nodes[on]), np.ascontiguousarray(k[on])

    def apply(self, model, state) -> None:
        p, n = self.point, self.normal
        rx, ry, rz, self._E = wall_kernels.plane_tie(self.nodes, state.x, p[0], p[1], p[2], n[0], n[1], n[2],
                                                     self.k, state.force)
        self._reaction = np.array([rx, ry, rz])

    def energies(self) -> dict[str, float]:
        return {"ALLCE": self._E}

    def record(self) -> dict:
        return {"force": self._reaction.copy()}

    def summary(self) -> dict:
        return {}
