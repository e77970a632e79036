"""Particle contact in a periodic cell: ghost images of the particles, folded back.

The particles tile space with the cell, a parallelepiped of edge vectors the columns of the cell
matrix H(t) (mm; a box of edge lengths L(t) is H = diag(L); the cell follows the prescribed
macroscopic deformation, shear included). A particle near a face meets the images of the particles
on the opposite side, its own image included (one particle in a cubic cell is the simple-cubic
packing). The contact kernels are those of ``mpfem.contact.penalty.ParticleContact``, run on an
extended model with *ghost parts*: for every particle p, 26 copies of its surface (its surface
nodes and facets, the same connectivity, the same penalty stiffnesses) at::

    x_ghost = x[src] + H(t) o,     v_ghost = v[src] + dH/dt o

with o an integer offset (cells) from the ghost part's table. Which copies may touch is decided
at each broad-phase rebuild (the contact set is fixed between rebuilds, as in ParticleContact):

- frame: the cell placed around the particles' mean centre (bounding-box centres); particle p
  lies in its cell w_p of that frame (w_p = floor of its fractional coordinates H^-1 (c_p -
  origin), in {-1, 0, 1}^3, else InstabilityError), so its wrapped copy is W_p = x_p - H w_p;
  the ghost table of p holds the offsets
  {-1, 0, 1}^3 - w_p less 0 (the particle itself), which contains W_p and its 26 neighbours;
- pairs: W_p with W_q + H s for s in {-1, 0, 1}^3, when their bounding boxes (translated with
  the copies) come within
  GHOST_MARGIN_SKINS skins; once per physical contact (W_p with W_q + s is W_q with W_p - s):
  p < q, or p = q (its own image) with the first non-zero component of s positive.

So a particle may cross a face (or drift by any amount within the frame's rule) without losing
a contact. Contact forces on ghost nodes are added to their source nodes: the image of a
particle pushes the particle, every contact's action and reaction land on real nodes, and the
total contact force on the real nodes is zero (momentum is conserved). The springs' row sums of
ghost nodes are added to their sources' rows too (a ghost node moves with its source and
carries its mass), so the stable increment counts both ends of every spring.

Energy: the images move by dH o beyond their sources, which the solver does not see; the work
of the cell's deformation on the particles, ALLWK += -sum_ghosts f_g . (dH o_g) = F : dH with
the cell force F_ij = -sum_g f_g,i o_g,j (trapezoidal rule), keeps the energy balance.

Limits: a particle must be smaller than the cell's smallest edge less two skins (it meets only
the copies in the 27 cells around its own). When a particle's cell w_p changes at a rebuild,
its ghost parts take new offsets, and the friction history of the contacts with those images
restarts (they are new slots to the kernels). ParticleContact's initial-overlap check does not
see overlaps with images (lattice packings have none).

Cost: every particle carries 26 ghost copies of its surface (the extended arrays are 27 times
the surface), but only the copies in an allowed pair (the *active* ghosts of the last rebuild)
are placed, zeroed and folded back at each increment; the others can touch nothing until the
next rebuild, which places every copy again before the broad phase sees them. The rebuild test
(some contact node moved more than half a skin since the last build) is taken over the copies
without placing them: a ghost of source a at offset o moved by u_a + dH o since the build (u_a
its source's displacement, dH the cell matrix's change), o over the 27 offsets {-1, 0, 1}^3 -
w_p (its own place included). The forces, the rebuild times and so the results are those of
placing every copy at every increment, to the bit up to the rounding of that test.
"""

from __future__ import annotations

import dataclasses
import itertools

import numba as nb
import numpy as np

from mpfem.contact.penalty import ParticleContact
from mpfem.contact.search import BroadPhase
from mpfem.contact.term_state import CheckpointedTerm
from mpfem.errors import InstabilityError

#: The ghost (q, s) may touch particle p when their bounding boxes come within this many
#: broad-phase skins: one skin for the broad phase's own reach (a node within a skin of a facet's
#: box), one as an allowance for the boxes of the nodes against those of the facets.
GHOST_MARGIN_SKINS = 2.0

#: The 27 cells around a cell (its own included), in a fixed order.
CUBE = np.array(list(itertools.product((-1, 0, 1), repeat=3)), dtype=np.int64)
#: Ghost copies per particle: the 27 cells around its own, less the particle itself.
IMAGES = 26


def image_offsets(wrap) -> np.ndarray:
    """(26, 3) offsets (cells) of the ghosts of a particle in cell ``wrap`` of the frame: the
    27 cells around the frame's own, relative to the particle (CUBE - wrap), less 0 itself."""
    o = CUBE - np.asarray(wrap, dtype=np.int64)
    return o[np.any(o != 0, axis=1)].astype(np.float64)


def _positive(s) -> bool:
    """The first non-zero component of the shift is positive (one of each pair s, -s)."""
    nz = s[np.flatnonzero(s)]
    return bool(nz[0] > 0)


class PeriodicContact(CheckpointedTerm):
    """Penalty contact of the particles with each other and with their periodic images.

    contact: an unbound ``ParticleContact`` (friction, penalty, skin, tau_max as usual; no
    ``pairs``). cell: ``cell(t) -> (H (3, 3), dH/dt (3, 3))`` the cell matrix (mm, edge vectors
    as columns) and its rate (mm/s) at time t; a box may give its edge lengths L (3,) and their
    rates instead (H = diag(L)).
    """

    name = "contact"
    kind = "contact"
    CHECKPOINT_STATE = None

    def __init__(self, contact: ParticleContact, cell):
        self.inner = contact
        self.cell = cell

    # -- set-up ---------------------------------------------------------------------------------
    def bind(self, model) -> None:
        tris, owner, part = model.surface_triangles, model.surface_owner, model.surface_part
        P, n = len(model.parts), model.n_nodes
        L0, _ = self._cell(0.0)
        self.n_real, self.n_parts = n, P
        self.node_part = model.topology.node_part
        self.surface_nodes = model.surface_nodes
        #: cell index of each particle in the frame of the last rebuild, and each ghost part's
        #: offset o (cells): ghost part g = p * 26 + k of particle p at x[src] + H o
        self.wrap = np.zeros((P, 3), dtype=np.int64)
        self.offsets = np.ascontiguousarray(np.tile(image_offsets(np.zeros(3, dtype=np.int64)), (P, 1)))
        self.ghost_part_src = np.repeat(np.arange(P), IMAGES)
        ghost_src, ghost_part, g_tris, g_owner, g_part = [], [], [], [], []
        n_ext = n
        for p in range(P):
            ptris = tris[part == p]
            nodes, local = np.unique(ptris, return_inverse=True)
            for k in range(IMAGES):
                g = p * IMAGES + k
                ghost_src.append(nodes)
                ghost_part.append(np.full(nodes.size, g, dtype=np.int64))
                g_tris.append(n_ext + local.reshape(-1, 3))
                g_owner.append(owner[part == p])
                g_part.append(np.full(ptris.shape[0], P + g, dtype=np.int64))
                n_ext += nodes.size
        self.ghost_src = np.ascontiguousarray(np.concatenate(ghost_src), dtype=np.int64)
        self.ghost_part = np.ascontiguousarray(np.concatenate(ghost_part), dtype=np.int64)
        ext = _ExtendedModel(model, self, np.concatenate([tris, *g_tris]), np.concatenate([owner, *g_owner]),
                             np.concatenate([part, *g_part]), L0)  # L0: the cell matrix H at t = 0
        self.ext = ext
        self.inner.bind(ext)
        bp = self.inner.search
        self.inner.search = _GhostBroadPhase(bp.tris, bp.tri_part, bp.slaves, bp.slave_part,
                                             np.zeros_like(bp.allowed), bp.skin, self._select, self._moved)
        # the ghost slaves of the inner term, mapped to their source nodes (for the row sums)
        sl = self.inner.slaves
        self.n_real_slaves = int(np.count_nonzero(sl < n))  # the real ones first (sorted)
        self.slave_src = np.where(sl < n, sl, self.ghost_src[np.maximum(sl - n, 0)])
        self.spring_nodes = np.unique(self.slave_src)
        self._xs = _ProxyState(ext.geometry.X)
        #: the ghost nodes (indices into ghost_src) of the ghost parts in an allowed pair at the
        #: last rebuild, ascending; the edge lengths then (module docstring, cost)
        self.active = np.zeros(0, dtype=np.int64)
        self._H_build = L0.copy()  # the cell matrix at the last rebuild
        self.n_active_ghosts = 0
        self._work = 0.0
        self._H_prev = L0.copy()
        self._F_prev = np.zeros((3, 3))

    def _cell(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(H (3, 3) mm, dH/dt (3, 3) mm/s) at time t, from ``cell`` (a box's L: diagonal)."""
        H, Hdot = self.cell(t)
        H, Hdot = np.asarray(H, dtype=np.float64), np.asarray(Hdot, dtype=np.float64)
        if H.ndim == 1:
            H, Hdot = np.diag(H), np.diag(Hdot)
        return np.ascontiguousarray(H), np.ascontiguousarray(Hdot)

    def _extend(self, state) -> None:
        """The real nodes and the active ghosts into the extended state (module docstring, cost)."""
        H, Hdot = self._cell(state.t)
        e = self._xs
        extend_active(state.x, state.v, self.ghost_src, self.ghost_part, self.offsets, H, Hdot, self.active,
                      e.x, e.v, e.force)
        e.t, e.dt, e.step = state.t, state.dt, state.step

    def _moved(self, x_ref: np.ndarray, limit2: float) -> bool:
        """Whether some contact node, real or ghost, moved more than sqrt(limit2) mm since the
        last build (module docstring, cost); x_ref the broad phase's reference positions."""
        H, _ = self._cell(self._xs.t)
        n_real = self.n_real_slaves
        return image_displacement2(self.inner.slaves[:n_real], self.node_part, self.wrap, self._xs.x,
                                   x_ref[:n_real], H - self._H_build) > limit2

    def _select(self, x: np.ndarray, allowed: np.ndarray) -> None:
        """Before each broad-phase build: wrap the particles into the cell frame, place the
        images, and decide which copies may touch (module docstring)."""
        P, n, e = self.n_parts, self.n_real, self._xs
        H, Hdot = self._cell(e.t)
        extend_images(x[:n], e.v[:n], self.ghost_src, self.ghost_part, self.offsets, H, Hdot, x, e.v)  # every copy
        self._H_build = H.copy()
        surf = self.surface_nodes
        lo = np.full((P, 3), np.inf)
        hi = np.full((P, 3), -np.inf)
        np.minimum.at(lo, self.node_part[surf], x[surf])
        np.maximum.at(hi, self.node_part[surf], x[surf])
        centre = 0.5 * (lo + hi)
        origin = centre.mean(axis=0) - H @ np.full(3, 0.5)
        wrap = np.floor(np.linalg.solve(H, (centre - origin).T).T).astype(np.int64)
        if np.abs(wrap).max() > 1:
            raise InstabilityError("a particle left the periodic cell's frame by more than one cell edge",
                                   step=e.step, time=e.t, where=f"particle {int(np.abs(wrap).max(axis=1).argmax())}",
                                   cause="the packing drifted or the cell is smaller than a particle")
        if not np.array_equal(wrap, self.wrap):
            self.wrap[:] = wrap
            for p in range(P):
                self.offsets[p * IMAGES:(p + 1) * IMAGES] = image_offsets(wrap[p])
            extend_images(x[:n], e.v[:n], self.ghost_src, self.ghost_part, self.offsets, H, Hdot, x, e.v)
        allowed[:] = 0
        margin = GHOST_MARGIN_SKINS * self.inner.search.skin
        a_lo, a_hi = lo - wrap @ H.T, hi - wrap @ H.T  # the wrapped copies W_p = x_p - H w_p
        a_idx = np.array([self._copy(p, -wrap[p]) for p in range(P)])
        active = 0
        for s in CUBE:
            b_lo, b_hi = a_lo + H @ s, a_hi + H @ s
            near = np.all((a_lo[:, None] - margin <= b_hi[None]) & (b_lo[None] - margin <= a_hi[:, None]), axis=2)
            self_ok = _positive(s) if s.any() else False
            for p, q in zip(*np.nonzero(near)):
                if p < q or (p == q and self_ok):
                    i, j = a_idx[p], self._copy(q, s - wrap[q])
                    allowed[i, j] = allowed[j, i] = 1
                    active += 1
        self.n_active_ghosts = active
        ghost_touches = allowed[P:].any(axis=1)
        self.active = np.ascontiguousarray(np.flatnonzero(ghost_touches[self.ghost_part]), dtype=np.int64)
        e.force[:] = 0.0  # the copies no longer active keep no force (apply zeroes the active ones only)

    def _copy(self, q: int, o) -> int:
        """Part index in the extended model of particle q's copy at offset o (cells): q itself
        for o = 0, else its ghost part with that offset."""
        o = np.asarray(o)
        if not o.any():
            return int(q)
        rows = self.offsets[q * IMAGES:(q + 1) * IMAGES]
        k = int(np.flatnonzero(np.all(rows == o, axis=1))[0])
        return self.n_parts + q * IMAGES + k

    # -- Term protocol --------------------------------------------------------------------------
    def apply(self, model, state) -> None:
        self._extend(state)
        e, n = self._xs, self.n_real
        self.inner.apply(self.ext, e)
        # work of the cell's deformation on the particles: the images move by dH o beyond their
        # sources, against the forces on them (the solver sees the sources' motion only)
        H, _ = self._cell(state.t)
        F = fold_active(e.force, self.ghost_src, self.ghost_part, self.offsets, n, self.active, state.force)
        self._work += float(np.sum(0.5 * (F + self._F_prev) * (H - self._H_prev)))
        self._F_prev, self._H_prev = F, H.copy()

    def stable_dt(self, model) -> float:
        return model.penalty_stable_increment(*self.penalty_springs(model))

    def penalty_springs(self, model) -> tuple[np.ndarray, np.ndarray]:
        """(real nodes, row sums N/mm): the inner term's rows with the ghost nodes' rows added
        to their sources' (module docstring)."""
        _, rows = self.inner.row_springs()  # read only: fold_rows makes the array handed out
        return self.spring_nodes, fold_rows(self.slave_src, rows, self.n_real, self.spring_nodes)

    def springs_changed(self) -> bool:
        return self.inner.springs_changed()

    def energies(self) -> dict[str, float]:
        """The inner term's, with ALLWK plus the work of the cell's deformation (module docstring)."""
        out = dict(self.inner.energies())
        out["ALLWK"] = out.get("ALLWK", 0.0) + self._work
        return out

    def record(self) -> dict:
        out = self.inner.record()
        out["ghost_pairs"] = self.n_active_ghosts
        return out

    def summary(self) -> dict:
        return self.inner.summary()

    def overlap_volume(self, model, state) -> float:
        return self.inner.overlap_volume(self.ext, self._xs)

    # -- results ---------------------------------------------------------------------------------
    def node_forces(self) -> np.ndarray:
        """(n, 3) contact force on every real node at the last apply (N), ghosts folded back."""
        f = np.zeros((self.n_real, 3))
        fold_active(self._xs.force, self.ghost_src, self.ghost_part, self.offsets, self.n_real, self.active, f)
        return f

    def particle_pairs(self, model, state) -> dict:
        """ParticleContact.particle_pairs with the images named by their source particles: a
        contact with an image of q is a row (p, q), one with its own image a row (p, p)."""
        pp = self.inner.particle_pairs(self.ext, self._xs)
        P = self.n_parts
        src = np.concatenate([np.arange(P), self.ghost_part_src])
        a, b = src[pp["part_a"]], src[pp["part_b"]]
        swap = a > b
        pp["force"][swap] *= -1.0
        pp["part_a"], pp["part_b"] = np.minimum(a, b), np.maximum(a, b)
        return pp

    def virial(self) -> np.ndarray:
        """(3, 3) sum over the real nodes of x (x) f, f the contact force on the node with the
        images' forces folded back (N mm): each particle's forces at its own nodes. In static
        equilibrium it equals the volume integral of the particles' stresses (divergence
        theorem, particle by particle), the check of the cell's volume average."""
        return np.einsum("ni,nj->ij", self._xs.x[:self.n_real], self.node_forces())


@nb.njit(cache=True)
def extend_images(x, v, src, part, offsets, H, Hdot, xe, ve):
    """xe, ve (n + g, 3): the real nodes' x, v (mm, mm/s), then the images
    x_g = x[src_g] + H o_g, v_g = v[src_g] + dH/dt o_g, o_g = offsets[part_g] (cells; H (3, 3) mm)."""
    n = x.shape[0]
    for i in range(n):
        for d in range(3):
            xe[i, d] = x[i, d]
            ve[i, d] = v[i, d]
    for g in range(src.shape[0]):
        _place(x, v, src[g], offsets[part[g]], H, Hdot, n + g, xe, ve)


@nb.njit(cache=True, inline="always")
def _place(x, v, a, o, H, Hdot, i, xe, ve):
    """xe[i] = x[a] + H o, ve[i] = v[a] + dH/dt o (for a diagonal H the products with its zeros
    add exact zeros: the same bits as x + o_d L_d)."""
    for d in range(3):
        xe[i, d] = x[a, d] + (H[d, 0] * o[0] + H[d, 1] * o[1] + H[d, 2] * o[2])
        ve[i, d] = v[a, d] + (Hdot[d, 0] * o[0] + Hdot[d, 1] * o[1] + Hdot[d, 2] * o[2])


@nb.njit(cache=True)
def extend_active(x, v, src, part, offsets, H, Hdot, active, xe, ve, fe):
    """extend_images for the real nodes and the ghosts listed in ``active`` only, and their
    forces fe zeroed (the other ghosts keep their places and zero forces; module docstring)."""
    n = x.shape[0]
    for i in range(n):
        for d in range(3):
            xe[i, d] = x[i, d]
            ve[i, d] = v[i, d]
            fe[i, d] = 0.0
    for k in range(active.shape[0]):
        g = active[k]
        _place(x, v, src[g], offsets[part[g]], H, Hdot, n + g, xe, ve)
        for d in range(3):
            fe[n + g, d] = 0.0


@nb.njit(cache=True)
def image_displacement2(nodes, node_part, wrap, x, x_ref, dH):
    """Largest squared move (mm^2) since the last build over the contact nodes ``nodes`` and
    all their ghost copies: max over o in {-1, 0, 1}^3 - wrap_p of |x_a - x_ref + dH o|^2
    (module docstring, cost; dH (3, 3) mm the cell matrix's change)."""
    best = 0.0
    u = np.empty(3)
    for i in range(nodes.shape[0]):
        a = nodes[i]
        p = node_part[a]
        for d in range(3):
            u[d] = x[a, d] - x_ref[i, d]
        for c0 in range(-1, 2):
            o0 = c0 - wrap[p, 0]
            for c1 in range(-1, 2):
                o1 = c1 - wrap[p, 1]
                for c2 in range(-1, 2):
                    o2 = c2 - wrap[p, 2]
                    total = 0.0
                    for d in range(3):
                        w = u[d] + dH[d, 0] * o0 + dH[d, 1] * o1 + dH[d, 2] * o2
                        total += w * w
                    if total > best:
                        best = total
    return best


@nb.njit(cache=True)
def fold_rows(src, rows, n, nodes):
    """total[a] = sum of rows[i] over src[i] == a, a < n (N/mm; every slave, real and ghost, on
    its source node, added in the order of the slaves: the bits of np.bincount), returned at
    ``nodes``. One pass, for the selective mass term, which asks at every step."""
    total = np.zeros(n)
    for i in range(src.shape[0]):
        total[src[i]] += rows[i]
    out = np.empty(nodes.shape[0])
    for j in range(nodes.shape[0]):
        out[j] = total[nodes[j]]
    return out


@nb.njit(cache=True)
def fold_active(fe, src, part, offsets, n, active, force):
    """force[i] += fe[i] (real nodes), force[src_g] += fe[n + g] for the ghosts g in ``active``
    (the others carry no force; N); returns the cell's force F_ij = -sum_g fe[n + g, i] o_g,j
    (N), whose work F : dH is the cell's on the particles."""
    F = np.zeros((3, 3))
    for i in range(n):
        for d in range(3):
            force[i, d] += fe[i, d]
    for k in range(active.shape[0]):
        g = active[k]
        a = src[g]
        for d in range(3):
            f = fe[n + g, d]
            force[a, d] += f
            for j in range(3):
                F[d, j] -= f * offsets[part[g], j]
    return F


class _GhostBroadPhase(BroadPhase):
    """ParticleContact's broad phase with a hook that decides the allowed pairs before each build."""

    def __init__(self, tris, tri_part, slaves, slave_part, allowed, skin, select, moved):
        super().__init__(tris, tri_part, slaves, slave_part, allowed, skin)
        self.select = select
        self.moved = moved

    def build(self, x: np.ndarray) -> None:
        self.select(x, self.allowed)
        super().build(x)

    def update(self, x: np.ndarray) -> bool:
        """BroadPhase.update with the move test over the ghosts' virtual places (module docstring)."""
        if self.n_builds == 0 or self.moved(self.x_ref, self._limit2):
            self.build(x)
            return True
        return False


class _ExtendedModel:
    """The fields of a model that ParticleContact reads, with the ghost parts appended."""

    def __init__(self, model, term, tris, owner, part, H0):
        shift = term.offsets[term.ghost_part] @ H0.T  # H0 o per ghost node
        g = model.geometry
        X = np.ascontiguousarray(np.concatenate([g.X, g.X[term.ghost_src] + shift]))
        self.geometry = dataclasses.replace(g, X=X)  # the elements stay the real ones
        n = model.n_nodes
        self.n_nodes = X.shape[0]
        self.surface_triangles = np.ascontiguousarray(tris, dtype=np.int64)
        self.surface_owner = np.ascontiguousarray(owner, dtype=np.int64)
        self.surface_part = np.ascontiguousarray(part, dtype=np.int64)
        node_part = np.empty(self.n_nodes, dtype=np.int64)
        node_part[:n] = model.topology.node_part
        node_part[self.surface_triangles.ravel()] = np.repeat(self.surface_part, 3)
        self.topology = dataclasses.replace(model.topology, node_part=node_part)  # only node_part is extended
        self.parts = list(model.parts) + [None] * (term.n_parts * IMAGES)
        self.bulk_modulus_of_elements = model.bulk_modulus_of_elements

    def part_index(self, name):  # ParticleContact asks only with ``pairs``, which a periodic cell has not
        raise KeyError(name)


class _ProxyState:
    """The state fields ParticleContact.apply reads, on the extended node array."""

    def __init__(self, X):
        self.x = X.copy()
        self.v = np.zeros_like(X)
        self.force = np.zeros_like(X)
        self.t = 0.0
        self.dt = 0.0
        self.step = 0
