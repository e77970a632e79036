"""Geometric kernels on triangulated surfaces (NumPy): enclosed volume, generalised winding
number, triangle-pair crossings and scan-line voxelisation. Lengths in mm (or any one unit)."""

from __future__ import annotations

import numpy as np

#: Relative tolerance of the crossing test (fraction of the segment/triangle parameters): contacts
#: closer than this to an edge or a vertex do not count as crossings.
CROSSING_TOLERANCE = 1e-9


def enclosed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume of a closed triangulation, positive for outward faces (divergence theorem)."""
    t = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)


def winding_number(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray, chunk: int = 256) -> np.ndarray:
    """Generalised winding number of ``points`` (n, 3) w.r.t. the triangulation: ~1 inside, ~0
    outside a closed outward surface. Solid angles by Van Oosterom & Strackee (1983):
    tan(Omega / 2) = a . (b x c) / (|a||b||c| + (a.b)|c| + (b.c)|a| + (c.a)|b|)."""
    points = np.atleast_2d(np.asarray(points, dtype=np.float64))
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    out = np.empty(len(points))
    for s in range(0, len(points), chunk):
        p = points[s:s + chunk, None, None, :]
        r = tri[None] - p  # (c, k, 3, 3)
        a, b, c = r[..., 0, :], r[..., 1, :], r[..., 2, :]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        num = np.einsum("ckj,ckj->ck", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("ckj,ckj->ck", a, b) * lc + np.einsum("ckj,ckj->ck", b, c) * la \
            + np.einsum("ckj,ckj->ck", c, a) * lb
        out[s:s + chunk] = np.arctan2(num, den).sum(axis=1) / (2.0 * np.pi)
    return out


def _segments_cross_triangles(p, q, a, b, c, tol=CROSSING_TOLERANCE):
    """True where segment p->q passes through the interior of triangle (a, b, c) (Moller-Trumbore)."""
    d = q - p
    e1, e2 = b - a, c - a
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 1e-300
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = p - a
    u = np.einsum("ij,ij->i", s, h) * inv
    qv = np.cross(s, e1)
    v = np.einsum("ij,ij->i", d, qv) * inv
    t = np.einsum("ij,ij->i", e2, qv) * inv
    return ok & (u > tol) & (v > tol) & (u + v < 1 - tol) & (t > tol) & (t < 1 - tol)


def crossing_pairs(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Pairs (f, g) of triangles that share no vertex and whose interiors cross, (p, 2).

    Broad phase: triangles whose bounding boxes overlap (k-d tree on the box centres); narrow
    phase: any edge of one through the other. Coplanar overlaps are not detected."""
    from scipy.spatial import cKDTree

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    tri = v[f]
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    radius = float(np.linalg.norm(half, axis=1).max())
    pairs = cKDTree(centre).query_pairs(2.0 * radius, output_type="ndarray")
    if len(pairs) == 0:
        return np.empty((0, 2), dtype=np.int64)
    i, j = pairs[:, 0], pairs[:, 1]
    keep = np.all(np.abs(centre[i] - centre[j]) <= half[i] + half[j], axis=1)
    shared = (f[i][:, :, None] == f[j][:, None, :]).any(axis=(1, 2))
    i, j = i[keep & ~shared], j[keep & ~shared]
    hit = np.zeros(len(i), dtype=bool)
    for x, y in ((i, j), (j, i)):
        tx, ty = tri[x], tri[y]
        for e0, e1 in ((0, 1), (1, 2), (2, 0)):
            hit |= _segments_cross_triangles(tx[:, e0], tx[:, e1], ty[:, 0], ty[:, 1], ty[:, 2])
    return np.column_stack([i[hit], j[hit]])


def voxelize(vertices: np.ndarray, faces: np.ndarray, voxel: float, pad: int = 2):
    """Solid voxelisation of a closed surface by scan lines along z (parity of crossings).

    Returns ``(mask, origin)``: ``mask`` bool (nz, ny, nx), array axes (z, y, x); voxel (k, j, i)
    is the cube [origin + (i, j, k) voxel, origin + (i+1, j+1, k+1) voxel] (x, y, z order), and it is
    inside when its centre is. ``pad`` empty voxels surround the body."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    origin = lo - pad * voxel
    shape_xyz = np.ceil((hi - origin) / voxel).astype(int) + pad
    nx, ny, nz = shape_xyz
    # Column centres, nudged by an irrational fraction of a voxel so that no scan line passes
    # exactly through a vertex or an edge of a surface built on the same grid.
    nudge = voxel * 1e-6 * np.array([np.sqrt(2.0), np.sqrt(3.0)])
    tri = (v[f] - origin) / voxel  # in voxel units
    x, y, z = tri[..., 0], tri[..., 1], tri[..., 2]
    i0 = np.clip(np.ceil(x.min(axis=1) - 0.5).astype(int), 0, nx - 1)
    i1 = np.clip(np.floor(x.max(axis=1) - 0.5).astype(int), -1, nx - 1)
    j0 = np.clip(np.ceil(y.min(axis=1) - 0.5).astype(int), 0, ny - 1)
    j1 = np.clip(np.floor(y.max(axis=1) - 0.5).astype(int), -1, ny - 1)
    ni, nj = np.maximum(i1 - i0 + 1, 0), np.maximum(j1 - j0 + 1, 0)
    count = ni * nj
    t = np.repeat(np.arange(len(f)), count)
    local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    ci = i0[t] + local % np.maximum(ni[t], 1)
    cj = j0[t] + local // np.maximum(ni[t], 1)
    px = ci + 0.5 + nudge[0] / voxel
    py = cj + 0.5 + nudge[1] / voxel
    ax, ay, bx, by, cx, cy = x[t, 0], y[t, 0], x[t, 1], y[t, 1], x[t, 2], y[t, 2]
    area = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
    w0 = (bx - px) * (cy - py) - (cx - px) * (by - py)
    w1 = (cx - px) * (ay - py) - (ax - px) * (cy - py)
    w2 = area - w0 - w1
    sgn = np.sign(area)
    inside = (sgn != 0) & (w0 * sgn > 0) & (w1 * sgn > 0) & (w2 * sgn > 0)
    t, ci, cj, w0, w1, w2, area = t[inside], ci[inside], cj[inside], w0[inside], w1[inside], w2[inside], area[inside]
    zc = (w0 * z[t, 0] + w1 * z[t, 1] + w2 * z[t, 2]) / area
    col = cj * nx + ci
    order = np.lexsort((zc, col))
    col, zc = col[order], zc[order]
    mask = np.zeros((nz, ny, nx), dtype=bool)
    if len(col) == 0:
        return mask, origin
    starts = np.flatnonzero(np.r_[True, col[1:] != col[:-1]])
    counts = np.diff(np.r_[starts, len(col)])
    even = counts % 2 == 0  # columns with an odd count graze the surface; they are left empty
    rank = np.arange(len(col)) - np.repeat(starts, counts)
    use = np.repeat(even, counts)
    enter = use & (rank % 2 == 0)
    leave = np.r_[enter[:-1], False]
    zin, zout, c_in = zc[enter], zc[np.flatnonzero(leave) + 1], col[enter]
    k0 = np.clip(np.ceil(zin - 0.5).astype(int), 0, nz)
    k1 = np.clip(np.floor(zout - 0.5).astype(int) + 1, 0, nz)
    diff = np.zeros((ny * nx, nz + 1), dtype=np.int32)
    good = k1 > k0
    np.add.at(diff, (c_in[good], k0[good]), 1)
    np.add.at(diff, (c_in[good], k1[good]), -1)
    filled = np.cumsum(diff[:, :nz], axis=1) > 0  # (ny*nx, nz)
    mask[:] = filled.reshape(ny, nx, nz).transpose(2, 0, 1)
    return mask, origin
