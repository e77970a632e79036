"""Per-particle sums of ``post.particles`` in one pass (numba, serial), with the bits of the numpy
expressions they replace: ``np.bincount`` adds its weights bin by bin in input order, and each
weight here is the same product, rounded the same way, as the numpy weight arrays.

Element e of particle p = part[e], volume v_e (mm^3), corners x0..x3 (mm)::

    c_e          = (((x0 + x1) + x2) + x3) / 4                 element centroid (mm)
    volume[p]   += v_e,   centroid[p, i] += v_e c_e,i          (mm^3, mm^4)
    stress[p, k] += v_e sigma_e,k,   eqps[p] += v_e eqps_e      (N mm, mm^3)

Triangle t of particle p with corners y0, y1, y2 (mm)::

    n_t = (y1 - y0) x (y2 - y0),   area[p] += |n_t| / 2,   |n| = sqrt((n_x^2 + n_y^2) + n_z^2)   (mm^2)
"""

from __future__ import annotations

import math

import numba as nb


@nb.njit(cache=True)
def particle_sums(x, tets, part, v, stress, eqps, volume, centroid, stress_sum, eqps_sum):
    """The sums of the module docstring into ``volume`` (P,), ``centroid`` (P, 3),
    ``stress_sum`` (P, 6) and ``eqps_sum`` (P,), zeroed first; ``stress`` (m, 6) and ``eqps``
    (m,) may have no rows (then their sums stay zero)."""
    volume[:] = 0.0
    centroid[:] = 0.0
    stress_sum[:] = 0.0
    eqps_sum[:] = 0.0
    with_stress = stress.shape[0] > 0
    with_eqps = eqps.shape[0] > 0
    for e in range(tets.shape[0]):
        p = part[e]
        w = v[e]
        volume[p] += w
        a, b, c, d = tets[e, 0], tets[e, 1], tets[e, 2], tets[e, 3]
        for i in range(3):
            centroid[p, i] += w * ((((x[a, i] + x[b, i]) + x[c, i]) + x[d, i]) / 4.0)
        if with_stress:
            for k in range(6):
                stress_sum[p, k] += w * stress[e, k]
        if with_eqps:
            eqps_sum[p] += w * eqps[e]


@nb.njit(cache=True)
def triangle_area_sums(x, tris, part, area):
    """``area`` (P,) += the areas of the triangles ``tris`` (t, 3) of each particle (module
    docstring), zeroed first."""
    area[:] = 0.0
    for t in range(tris.shape[0]):
        a, b, c = tris[t, 0], tris[t, 1], tris[t, 2]
        ux = x[b, 0] - x[a, 0]
        uy = x[b, 1] - x[a, 1]
        uz = x[b, 2] - x[a, 2]
        wx = x[c, 0] - x[a, 0]
        wy = x[c, 1] - x[a, 1]
        wz = x[c, 2] - x[a, 2]
        nx = uy * wz - uz * wy
        ny = uz * wx - ux * wz
        nz = ux * wy - uy * wx
        area[part[t]] += 0.5 * math.sqrt((nx * nx + ny * ny) + nz * nz)
