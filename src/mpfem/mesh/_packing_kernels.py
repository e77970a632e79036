"""numba kernels of the packing generator (``mpfem.mesh.packing``): the separating-plane overlaps
of near granule pairs and their gradients, and the tables of the support-vertex climb.

They do the arithmetic of the NumPy expressions they replace in the same order (a three-term
dot product x . y as ``np.einsum`` sums it, (x0 y0 + x2 y2) + x1 y1, see ``dot3``; the first
maximiser on ties), so a packing comes out bit for bit as before
(``tests/mesh/test_packing_speed.py`` checks it against the NumPy expressions).

The support vertex argmax_v v . u of a granule is found by a climb over the edges of the
convex hull of its vertices (``support_tables``): a vertex of a convex polytope where no edge
raises v . u maximises it over the polytope, hence over all the granule's vertices (the maximum
of a linear function over a set is its maximum over the set's hull). The climb starts at the
maximiser for the centre direction of the cube-map cell that holds u (``CUBE_CELLS`` cells per
cube-face edge), close to the end, instead of testing all the vertices. Against
the brute force it can differ only where two vertices tie to round-off (the test checks the
bits on a packing's pairs).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

#: Smallest centre distance (mm) used as a divisor (two centres on top of each other).
TINY_DISTANCE = 1e-300
#: Cube-map cells per cube-face edge of the climb's start table: 6 x 4 x 4 = 96 directions,
#: about 20 degrees apart (the 162-vertex granule's vertices are about 16 degrees apart).
CUBE_CELLS = 4


@nb.njit(cache=True)
def dot3(x0, x1, x2, y0, y1, y2):
    """x . y of two 3-vectors, summed in ``np.einsum``'s order: (x0 y0 + x2 y2) + x1 y1."""
    return (x0 * y0 + x2 * y2) + x1 * y1


@nb.njit(cache=True)
def _support_vertex(rel, k, u0, u1, u2):
    """Index of the vertex of granule k (``rel[k]``, (nv, 3) mm relative to its centre) farthest
    along (u0, u1, u2): argmax_v rel[k, v] . u, the first on ties."""
    best, arg = -np.inf, 0
    for v in range(rel.shape[1]):
        s = dot3(rel[k, v, 0], rel[k, v, 1], rel[k, v, 2], u0, u1, u2)
        if s > best:
            best, arg = s, v
    return arg


@nb.njit(cache=True)
def cube_cell(u0, u1, u2, cells):
    """Index of the cube-map cell of direction u: the face (the largest |u_k|, first on ties,
    and its sign), then the cell of the other two components over |u_k|, in [-1, 1]."""
    a0, a1, a2 = abs(u0), abs(u1), abs(u2)
    if a0 >= a1 and a0 >= a2:
        axis, major, x, y = 0, u0, u1, u2
    elif a1 >= a2:
        axis, major, x, y = 1, u1, u0, u2
    else:
        axis, major, x, y = 2, u2, u0, u1
    side = 1 if major >= 0.0 else 0
    m = max(abs(major), TINY_DISTANCE)
    ix = min(max(int((x / m + 1.0) * 0.5 * cells), 0), cells - 1)
    iy = min(max(int((y / m + 1.0) * 0.5 * cells), 0), cells - 1)
    return ((axis * 2 + side) * cells + ix) * cells + iy


@nb.njit(cache=True)
def start_table(rel, directions, cells):
    """start[k, cell]: granule k's support vertex (brute force) for each cell's centre direction."""
    n, nd = rel.shape[0], directions.shape[0]
    out = np.full((n, cells * cells * 6), -1, dtype=np.int64)
    for k in range(n):
        for d in range(nd):
            cell = cube_cell(directions[d, 0], directions[d, 1], directions[d, 2], cells)
            out[k, cell] = _support_vertex(rel, k, directions[d, 0], directions[d, 1], directions[d, 2])
    return out


@nb.njit(cache=True)
def _climb(rel, k, u0, u1, u2, adj, start, cells):
    """argmax_v rel[k, v] . u by the climb over the hull edges ``adj[k]`` (module docstring):
    to the neighbour of largest v . u while it is larger, or equal with a smaller index (the
    brute force's first maximiser on ties)."""
    cur = start[k, cube_cell(u0, u1, u2, cells)]
    best = dot3(rel[k, cur, 0], rel[k, cur, 1], rel[k, cur, 2], u0, u1, u2)
    while True:
        nxt, nxt_s = cur, best
        for e in range(adj.shape[2]):
            q = adj[k, cur, e]
            if q < 0:
                break
            s = dot3(rel[k, q, 0], rel[k, q, 1], rel[k, q, 2], u0, u1, u2)
            if s > nxt_s or (s == nxt_s and q < nxt):
                nxt, nxt_s = q, s
        if nxt == cur:
            return cur
        cur, best = nxt, nxt_s


@nb.njit(cache=True)
def pair_overlaps(c, rel, i, j, shift, gap, with_gradient, adj, start):
    """Overlaps o_p = h_i(u) + h_j(-u) + gap - d (mm) of the pairs p = (i[p], j[p]) and, with
    ``with_gradient``, do/dc_j (p, 3) (zeros otherwise).

    d = |c_j + shift_p - c_i|, u = (c_j + shift_p - c_i) / d, h_i(u) = max_v rel_i,v . u the
    support function of granule i about its centre; with the maximising vertices v_i, v_j and
    w = v_i - v_j: o = w . u + gap - d, do/dc_j = (w - (w . u) u) / d - u. ``adj``, ``start``:
    the hull climb's tables (``support_tables``), or empty (adj.shape[0] == 0): every vertex tested."""
    n = i.size
    climb = adj.shape[0] > 0
    o = np.empty(n)
    grad = np.zeros((n, 3))
    for p in range(n):
        a, b = i[p], j[p]
        d0 = c[b, 0] + shift[p, 0] - c[a, 0]
        d1 = c[b, 1] + shift[p, 1] - c[a, 1]
        d2 = c[b, 2] + shift[p, 2] - c[a, 2]
        dist = max(math.sqrt(d0 * d0 + d1 * d1 + d2 * d2), TINY_DISTANCE)
        u0, u1, u2 = d0 / dist, d1 / dist, d2 / dist
        if climb:
            va = _climb(rel, a, u0, u1, u2, adj, start, CUBE_CELLS)
            vb = _climb(rel, b, -u0, -u1, -u2, adj, start, CUBE_CELLS)
        else:
            va = _support_vertex(rel, a, u0, u1, u2)
            vb = _support_vertex(rel, b, -u0, -u1, -u2)
        w0 = rel[a, va, 0] - rel[b, vb, 0]
        w1 = rel[a, va, 1] - rel[b, vb, 1]
        w2 = rel[a, va, 2] - rel[b, vb, 2]
        wu = dot3(w0, w1, w2, u0, u1, u2)
        o[p] = wu + gap - dist
        if with_gradient:
            grad[p, 0] = (w0 - wu * u0) / dist - u0
            grad[p, 1] = (w1 - wu * u1) / dist - u1
            grad[p, 2] = (w2 - wu * u2) / dist - u2
    return o, grad


def support_tables(rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(adj, start) of the hull climb for granules ``rel`` (n, nv, 3) mm about their centres:
    adj[k, v] the hull neighbours of vertex v of granule k (-1 padded; none for a vertex inside
    the hull), start[k, cell] the climb's first vertex per cube-map cell (``start_table``)."""
    from scipy.spatial import ConvexHull

    n, nv = rel.shape[0], rel.shape[1]
    neighbours = []
    for k in range(n):
        tri = ConvexHull(rel[k]).simplices
        edges = np.unique(np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1), axis=0)
        neighbours.append(np.concatenate([edges, edges[:, ::-1]]))
    degree = max(int(np.bincount(e[:, 0], minlength=nv).max()) for e in neighbours)
    adj = np.full((n, nv, degree), -1, dtype=np.int64)
    for k, e in enumerate(neighbours):
        e = e[np.lexsort((e[:, 1], e[:, 0]))]
        first = np.searchsorted(e[:, 0], e[:, 0])      # where each vertex's list begins
        adj[k, e[:, 0], np.arange(len(e)) - first] = e[:, 1]
    cells = CUBE_CELLS
    g = (np.arange(cells) + 0.5) / cells * 2.0 - 1.0
    x, y = np.meshgrid(g, g, indexing="ij")
    directions = []
    for axis in range(3):
        for side in (-1.0, 1.0):
            d = np.empty((cells * cells, 3))
            other = [a for a in range(3) if a != axis]
            d[:, axis] = side
            d[:, other[0]], d[:, other[1]] = x.ravel(), y.ravel()
            directions.append(d / np.linalg.norm(d, axis=1, keepdims=True))
    start = start_table(np.ascontiguousarray(rel), np.concatenate(directions), cells)
    if np.any(start < 0):
        raise RuntimeError("a cube-map cell without a start vertex")  # every cell has its centre direction
    return adj, start


#: The brute-force tables of ``pair_overlaps`` (every vertex tested).
NO_TABLES = (np.zeros((0, 0, 0), dtype=np.int64), np.zeros((0, 0), dtype=np.int64))
