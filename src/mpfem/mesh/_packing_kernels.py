"""numba kernels of the packing generator (``mpfem.mesh.packing``): the separating-plane overlaps
of near granule pairs and their gradients, and the random sequential addition's overlap test.

They do the arithmetic of the NumPy expressions they replace in the same order (a three-term
dot product x . y as ``np.einsum`` sums it, (x0 y0 + x2 y2) + x1 y1, see ``dot3``; the first
maximiser on ties), so a packing comes out bit for bit as before
(``tests/mesh/test_packing_speed.py`` checks it against the NumPy expressions).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

#: Smallest centre distance (mm) used as a divisor (two centres on top of each other).
TINY_DISTANCE = 1e-300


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
def pair_overlaps(c, rel, i, j, shift, gap, with_gradient):
    """Overlaps o_p = h_i(u) + h_j(-u) + gap - d (mm) of the pairs p = (i[p], j[p]) and, with
    ``with_gradient``, do/dc_j (p, 3) (zeros otherwise).

    d = |c_j + shift_p - c_i|, u = (c_j + shift_p - c_i) / d, h_i(u) = max_v rel_i,v . u the
    support function of granule i about its centre; with the maximising vertices v_i, v_j and
    w = v_i - v_j: o = w . u + gap - d, do/dc_j = (w - (w . u) u) / d - u."""
    n = i.size
    o = np.empty(n)
    grad = np.zeros((n, 3))
    for p in range(n):
        a, b = i[p], j[p]
        d0 = c[b, 0] + shift[p, 0] - c[a, 0]
        d1 = c[b, 1] + shift[p, 1] - c[a, 1]
        d2 = c[b, 2] + shift[p, 2] - c[a, 2]
        dist = max(math.sqrt(d0 * d0 + d1 * d1 + d2 * d2), TINY_DISTANCE)
        u0, u1, u2 = d0 / dist, d1 / dist, d2 / dist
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
