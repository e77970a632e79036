"""Broad phase of particle-particle contact: a uniform grid over surface-triangle boxes.

Candidate pairs (slave node s, master triangle t) are those with

    part(s) != part(t),  (part(s), part(t)) allowed,  x_s inside box(t) grown by ``skin``

at the positions of the last build. The list is rebuilt when some contact node has moved more
than skin / 2 since that build. Between builds every node has moved less than skin / 2, so a
node that touches a triangle (or penetrates it by less than the skin) was inside the triangle's
grown box at the build: the list cannot miss a contact that starts between builds.

Grid: cell edge h = the mean over the grown boxes of each box's largest edge (a typical box
overlaps 2 x 2 x 2 cells, the largest a few more), origin at the lower corner of all boxes; the
cell count is capped (h grows) so that a stray node cannot blow up the memory. The cell size
changes only the work, never the candidates: a node looks in its own cell, where every box
that holds it is listed, in triangle order. (Until session 6 h was the largest box edge: on the
default job's 8,640 facets its 600 cells held ~55 facets each, and a slave node tested them
all; the mean box edge halves the candidate pass there, the same lists.) Each triangle is listed in every cell its box overlaps (a
counting sort, serial, in triangle order); each slave node looks only in its own cell.

Pair slots: the candidates of each slave node are then grouped by the part of their triangle
(parts in increasing order, triangles in increasing order within a part). Each group is one
*slot*, the pair (slave node, other part): ``slot_ptr`` (s + 1,) slave -> slots, ``slot_part``
(n,) the other part of each slot, ``slot_cand_ptr`` (n + 1,) slot -> its candidates in
``cand_tri``. The narrow phase keeps the closest facet of every slot, so a node that touches
two particles feels both. The layout is the same on any number of threads.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numba import prange

from mpfem.contact._kernels import max_displacement2

#: The grid holds at most this many cells per master triangle (then the cells grow).
MAX_CELLS_PER_TRIANGLE = 8
#: Integer type of ``cand_vtx`` (node numbers; the model's nodes fit int32, ``solver.model.INDEX``):
#: 12 bytes per candidate facet in the narrow phase's stream.
CANDIDATE_VERTEX_INDEX = np.int32
#: Integer type of ``grid_candidates``' scratch list of triangle numbers (a model's triangles fit
#: int32 like its nodes): its transient memory is 4 bytes per box test, a slave's cell length
#: (~45 entries a slave: ~30 MB at 1,000 particles, ~300 MB at 10,000).
CANDIDATE_SCRATCH_INDEX = np.int32


@nb.njit(cache=True, parallel=True)
def triangle_boxes(tris, x, skin, boxes):
    """boxes[t] = (xmin, ymin, zmin, xmax, ymax, zmax) of triangle t grown by skin."""
    for t in prange(tris.shape[0]):
        for d in range(3):
            a = x[tris[t, 0], d]
            b = x[tris[t, 1], d]
            c = x[tris[t, 2], d]
            boxes[t, d] = min(a, min(b, c)) - skin
            boxes[t, d + 3] = max(a, max(b, c)) + skin


@nb.njit(cache=True, inline="always")
def _cell(v, origin, inv_h, n):
    """The grid index along one axis of coordinate v (mm), clamped to [0, n): floor((v - origin)
    inv_h), inv_h the inverse cell edge (1/mm; a product, not a division: any monotone rule gives
    the same candidates, boxes and nodes being placed by the same one)."""
    i = int(math.floor((v - origin) * inv_h))
    if i < 0:
        return 0
    if i >= n:
        return n - 1
    return i


@nb.njit(cache=True, inline="always")
def _cell_range(boxes, t, ox, oy, oz, inv_h, nx, ny, nz):
    """(i0, i1, j0, j1, k0, k1): the grid cells, clamped to the grid, that box t overlaps."""
    return (_cell(boxes[t, 0], ox, inv_h, nx), _cell(boxes[t, 3], ox, inv_h, nx),
            _cell(boxes[t, 1], oy, inv_h, ny), _cell(boxes[t, 4], oy, inv_h, ny),
            _cell(boxes[t, 2], oz, inv_h, nz), _cell(boxes[t, 5], oz, inv_h, nz))


@nb.njit(cache=True)
def grid_fill(boxes, ox, oy, oz, inv_h, nx, ny, nz):
    """Cell -> triangle CSR (cell_ptr (nx ny nz + 1,), cell_tri), serial in triangle order."""
    ncell = nx * ny * nz
    counts = np.zeros(ncell + 1, dtype=np.int64)
    for t in range(boxes.shape[0]):
        i0, i1, j0, j1, k0, k1 = _cell_range(boxes, t, ox, oy, oz, inv_h, nx, ny, nz)
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                for k in range(k0, k1 + 1):
                    counts[(i * ny + j) * nz + k + 1] += 1
    for c in range(ncell):
        counts[c + 1] += counts[c]
    cell_tri = np.empty(counts[ncell], dtype=np.int64)
    fill = counts[:ncell].copy()
    for t in range(boxes.shape[0]):
        i0, i1, j0, j1, k0, k1 = _cell_range(boxes, t, ox, oy, oz, inv_h, nx, ny, nz)
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                for k in range(k0, k1 + 1):
                    c = (i * ny + j) * nz + k
                    cell_tri[fill[c]] = t
                    fill[c] += 1
    return counts, cell_tri


@nb.njit(cache=True, inline="always")
def _point_cell(x, a, ox, oy, oz, inv_h, nx, ny, nz):
    """(px, py, pz, c): node a's position and the grid cell it lies in (clamped to the grid)."""
    px = x[a, 0]
    py = x[a, 1]
    pz = x[a, 2]
    return px, py, pz, (_cell(px, ox, inv_h, nx) * ny + _cell(py, oy, inv_h, ny)) * nz + _cell(pz, oz, inv_h, nz)


@nb.njit(cache=True, inline="always")
def _accept(px, py, pz, b, t, sp, tri_part, allowed):
    tp = tri_part[t]
    if tp == sp or allowed[sp, tp] == 0:
        return False
    return (b[t, 0] <= px <= b[t, 3]) and (b[t, 1] <= py <= b[t, 4]) and (b[t, 2] <= pz <= b[t, 5])


@nb.njit(cache=True, parallel=True)
def grid_candidates(slaves, slave_part, x, boxes, tri_part, allowed, cell_ptr, cell_tri, ox, oy, oz, inv_h,
                    nx, ny, nz):
    """Slave -> candidate triangle CSR (cand_ptr (s + 1,), cand_tri), slave-parallel, each box
    tested once: a slave's accepted triangles are written, in its cell's order, into its own
    room of a scratch list (room = its cell's length, an upper bound), then moved up into the
    CSR. (Until session 9 two passes, one counting and one writing, made every test twice: two
    thirds of a build's time, the same lists.)"""
    s = slaves.shape[0]
    cell = np.empty(s, dtype=np.int64)
    room = np.zeros(s + 1, dtype=np.int64)
    for i in prange(s):
        c = _point_cell(x, slaves[i], ox, oy, oz, inv_h, nx, ny, nz)[3]
        cell[i] = c
        room[i + 1] = cell_ptr[c + 1] - cell_ptr[c]
    for i in range(s):
        room[i + 1] += room[i]
    found = np.empty(room[s], dtype=CANDIDATE_SCRATCH_INDEX)
    count = np.zeros(s + 1, dtype=np.int64)
    for i in prange(s):
        a = slaves[i]
        px = x[a, 0]
        py = x[a, 1]
        pz = x[a, 2]
        c = cell[i]
        w = room[i]
        for q in range(cell_ptr[c], cell_ptr[c + 1]):
            t = cell_tri[q]
            if _accept(px, py, pz, boxes, t, slave_part[i], tri_part, allowed):
                found[w] = t
                w += 1
        count[i + 1] = w - room[i]
    for i in range(s):
        count[i + 1] += count[i]
    cand = np.empty(count[s], dtype=np.int64)
    for i in prange(s):
        lo = room[i]
        w = count[i]
        for q in range(count[i + 1] - w):
            cand[w + q] = found[lo + q]
    return count, cand


@nb.njit(cache=True, parallel=True)
def group_by_part(cand_ptr, cand_tri, tri_part):
    """Group each slave's candidates by part: a stable sort by part within each slave's
    candidates (parts in increasing order, the candidates' order kept within a part), in place
    of a copy, slave-parallel (each slave writes its own range: the same layout on any thread
    count), no allocation per slave.

    Returns (slot_ptr (s + 1,), slot_part (n,), slot_cand_ptr (n + 1,), cand_grouped (nnz,)).
    """
    s = cand_ptr.shape[0] - 1
    grouped = cand_tri.copy()
    count = np.zeros(s + 1, dtype=np.int64)
    for i in prange(s):
        lo = cand_ptr[i]
        hi = cand_ptr[i + 1]
        for q in range(lo + 1, hi):  # insertion sort (stable): a slave has a few candidates
            t = grouped[q]
            p = tri_part[t]
            r = q - 1
            while r >= lo and tri_part[grouped[r]] > p:
                grouped[r + 1] = grouped[r]
                r -= 1
            grouped[r + 1] = t
        n = 0
        for q in range(lo, hi):
            if q == lo or tri_part[grouped[q]] != tri_part[grouped[q - 1]]:
                n += 1
        count[i + 1] = n
    slot_ptr = np.zeros(s + 1, dtype=np.int64)
    for i in range(s):
        slot_ptr[i + 1] = slot_ptr[i] + count[i + 1]
    n = slot_ptr[s]
    slot_part = np.empty(n, dtype=np.int64)
    slot_cand_ptr = np.zeros(n + 1, dtype=np.int64)
    for i in prange(s):
        j = slot_ptr[i]
        hi = cand_ptr[i + 1]
        for q in range(cand_ptr[i], hi):
            if q + 1 == hi or tri_part[grouped[q + 1]] != tri_part[grouped[q]]:
                slot_part[j] = tri_part[grouped[q]]
                slot_cand_ptr[j + 1] = q + 1
                j += 1
    return slot_ptr, slot_part, slot_cand_ptr, grouped


@nb.njit(cache=True, parallel=True)
def candidate_vertices(tris, cand_tri, out):
    """out[q] = tris[cand_tri[q]] (out (nnz, 3), CANDIDATE_VERTEX_INDEX): the candidates'
    corners in one pass, candidate-parallel (numpy's gather and cast made an int64 copy first)."""
    for q in prange(cand_tri.shape[0]):
        t = cand_tri[q]
        for j in range(3):
            out[q, j] = tris[t, j]
    return out


@nb.njit(cache=True)
def box_extent(boxes, lo, hi):
    """lo (3,), hi (3,) <- the corners of the union of the boxes; returns the mean over the
    boxes of each box's largest edge (mm). One serial pass."""
    for d in range(3):
        lo[d] = math.inf
        hi[d] = -math.inf
    total = 0.0
    for t in range(boxes.shape[0]):
        edge = 0.0
        for d in range(3):
            lo[d] = min(lo[d], boxes[t, d])
            hi[d] = max(hi[d], boxes[t, d + 3])
            edge = max(edge, boxes[t, d + 3] - boxes[t, d])
        total += edge
    return total / boxes.shape[0]


def grid_shape(boxes: np.ndarray, max_cells: int) -> tuple[np.ndarray, float, tuple[int, int, int]]:
    """(origin (3,), cell edge h, (nx, ny, nz)) of the grid over the boxes (module docstring)."""
    lo, hi = np.empty(3), np.empty(3)
    h = float(box_extent(boxes, lo, hi))
    span = np.maximum(hi - lo, h)
    dims = np.maximum(np.ceil(span / h).astype(np.int64), 1)
    total = float(np.prod(dims.astype(np.float64)))
    if total > max_cells:
        h *= (total / max_cells) ** (1.0 / 3.0) * (1.0 + 1e-12)
        dims = np.maximum(np.ceil(span / h).astype(np.int64), 1)
    return lo, h, (int(dims[0]), int(dims[1]), int(dims[2]))


class BroadPhase:
    """Candidate (slave node, master triangle) pairs on a uniform grid; see the module docstring.

    tris (k, 3), tri_part (k,): master triangles and their parts; slaves (s,), slave_part (s,):
    slave nodes and their parts; allowed (P, P) int8: which part pairs may touch (symmetric);
    skin (mm). After ``build(x)``: ``cand_ptr`` (s + 1,), ``cand_tri`` (nnz,, grouped by part),
    ``cand_vtx`` (nnz, 3) their corners, and the pair slots ``slot_ptr``, ``slot_part``,
    ``slot_cand_ptr`` (module docstring).
    """

    def __init__(self, tris, tri_part, slaves, slave_part, allowed, skin: float):
        self.tris = np.ascontiguousarray(tris, dtype=np.int64)
        self.tri_part = np.ascontiguousarray(tri_part, dtype=np.int64)
        self.slaves = np.ascontiguousarray(slaves, dtype=np.int64)
        self.slave_part = np.ascontiguousarray(slave_part, dtype=np.int64)
        self.allowed = np.ascontiguousarray(allowed, dtype=np.int8)
        self.skin = float(skin)
        self.boxes = np.empty((self.tris.shape[0], 6))
        self.x_ref = np.empty((self.slaves.shape[0], 3))
        self.cand_ptr = np.zeros(self.slaves.shape[0] + 1, dtype=np.int64)
        self.cand_tri = np.zeros(0, dtype=np.int64)
        self.slot_ptr = np.zeros(self.slaves.shape[0] + 1, dtype=np.int64)
        self.slot_part = np.zeros(0, dtype=np.int64)
        self.slot_cand_ptr = np.zeros(1, dtype=np.int64)
        self.cand_vtx = np.zeros((0, 3), dtype=CANDIDATE_VERTEX_INDEX)
        self.n_builds = 0
        self._limit2 = (0.5 * self.skin) ** 2
        self._max_cells = max(MAX_CELLS_PER_TRIANGLE * self.tris.shape[0], 64)

    def build(self, x: np.ndarray) -> None:
        if self.tris.shape[0] == 0 or self.slaves.shape[0] == 0:
            return
        triangle_boxes(self.tris, x, self.skin, self.boxes)
        lo, h, (nx, ny, nz) = grid_shape(self.boxes, self._max_cells)
        inv_h = 1.0 / h
        cell_ptr, cell_tri = grid_fill(self.boxes, lo[0], lo[1], lo[2], inv_h, nx, ny, nz)
        self.cand_ptr, self.cand_tri = grid_candidates(self.slaves, self.slave_part, x, self.boxes, self.tri_part,
                                                       self.allowed, cell_ptr, cell_tri, lo[0], lo[1], lo[2], inv_h,
                                                       nx, ny, nz)
        self.slot_ptr, self.slot_part, self.slot_cand_ptr, self.cand_tri = group_by_part(
            self.cand_ptr, self.cand_tri, self.tri_part)
        self.derive_candidate_vertices()
        # every contact node is a slave node (slaves = the nodes of the master triangles)
        self.x_ref[:] = x[self.slaves]
        self.n_builds += 1

    def derive_candidate_vertices(self) -> None:
        """``cand_vtx`` = tris[cand_tri]: the corners of every candidate facet in candidate order,
        so that the narrow phase streams them instead of one random read of ``tris`` per
        candidate (derived: made again after a checkpoint's restore)."""
        self.cand_vtx = candidate_vertices(self.tris, self.cand_tri, np.empty((self.cand_tri.shape[0], 3),
                                                                            dtype=CANDIDATE_VERTEX_INDEX))

    def update(self, x: np.ndarray) -> bool:
        """Rebuild if some node moved more than skin / 2 since the last build; True if rebuilt."""
        if self.n_builds == 0 or max_displacement2(self.slaves, x, self.x_ref) > self._limit2:
            self.build(x)
            return True
        return False

    # count properties like mesh.core.TetMesh's: boilerplate of shape only, kept
    @property
    def n_slots(self) -> int:
        return int(self.slot_part.shape[0])

    @property
    def n_candidates(self) -> int:
        return int(self.cand_tri.shape[0])


def brute_force_candidates(tris, tri_part, slaves, slave_part, allowed, skin, x) -> list[set]:
    """The candidate sets by testing every (slave, triangle) pair (reference for the tests)."""
    p = x[tris]
    lo = p.min(axis=1) - skin
    hi = p.max(axis=1) + skin
    out = []
    for s, sp in zip(slaves, slave_part):
        inside = np.all((lo <= x[s]) & (x[s] <= hi), axis=1)
        ok = inside & (tri_part != sp) & (allowed[sp, tri_part] != 0)
        out.append(set(np.flatnonzero(ok).tolist()))
    return out
