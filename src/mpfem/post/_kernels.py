"""Per-particle sums of ``post.particles`` in one pass (numba, serial). ``particle_sums`` and
``triangle_area_sums`` have the bits of the numpy expressions they replaced: ``np.bincount`` adds
its weights bin by bin in input order, and each weight here is the same product, rounded the
same way, as the numpy weight arrays. ``j2_particle_sums`` reads a J2 group's state instead of
element stresses (below); it agrees with the element path to round-off.

Element e of particle p = part[e], volume v_e (mm^3), corners x0..x3 (mm)::

    c_e          = (((x0 + x1) + x2) + x3) / 4                 element centroid (mm)
    volume[p]   += v_e,   centroid[p, i] += v_e c_e,i          (mm^3, mm^4)
    stress[p, k] += v_e sigma_e,k,   eqps[p] += v_e eqps_e      (N mm, mm^3)

Straight from a J2 element group's state (``j2_particle_sums``, no (m, 6) element stresses): the
element Cauchy stress is sigma_e = tau'_e / J_e + p_e I (tau' the stored Kirchhoff deviator, J_e =
v_e / V0_e, p_e its mean stress), so v_e sigma_e = V0_e tau'_e + v_e p_e I::

    deviator[p, k] += V0_e tau'_e,k     (N mm; no J and no positions)
    mean[p]        += v_e p_e,   p_e = (p_a + p_b + p_c + p_d) / 4      averaged nodal pressure (tet4-anp)
                               or p_e = K ln J_e / J_e                   plain tet
    eqps[p]        += v_e eqps_e

(the volume and the centroid as above). An element with v_e <= 0 or not finite adds NaN to its
particle's deviator and mean, as the element path's NaN stress does.

Triangle t of particle p with corners y0, y1, y2 (mm)::

    n_t = (y1 - y0) x (y2 - y0),   area[p] += |n_t| / 2,   |n| = sqrt((n_x^2 + n_y^2) + n_z^2)   (mm^2)
"""

from __future__ import annotations

import math

import numba as nb


@nb.njit(cache=True, inline="always")
def _add_volume_and_centroid(e, p, w, x, tets, volume, centroid):
    """volume[p] += v_e and centroid[p] += v_e c_e of element e (module docstring), w = v_e."""
    volume[p] += w
    a, b, c, d = tets[e, 0], tets[e, 1], tets[e, 2], tets[e, 3]
    for i in range(3):
        centroid[p, i] += w * ((((x[a, i] + x[b, i]) + x[c, i]) + x[d, i]) / 4.0)


@nb.njit(cache=True)
def particle_sums(e0, e1, x, tets, part, v, stress, eqps, volume, centroid, stress_sum, eqps_sum):
    """Add the sums of the module docstring of elements e0 <= e < e1 to ``volume`` (P,),
    ``centroid`` (P, 3), ``stress_sum`` (P, 6) and ``eqps_sum`` (P,); ``stress`` (m, 6) and
    ``eqps`` (m,) may have no rows (then their sums are left alone)."""
    with_stress = stress.shape[0] > 0
    with_eqps = eqps.shape[0] > 0
    for e in range(e0, e1):
        p = part[e]
        w = v[e]
        _add_volume_and_centroid(e, p, w, x, tets, volume, centroid)
        if with_stress:
            for k in range(6):
                stress_sum[p, k] += w * stress[e, k]
        if with_eqps:
            eqps_sum[p] += w * eqps[e]


@nb.njit(cache=True)
def j2_particle_sums(e0, e1, x, tets, part, v, volume0, statevars, eqps_slot, p_source, elem_mat, mat_K, pressure,
                     volume, centroid, deviator, mean, eqps_sum):
    """Add the sums of the module docstring of J2 elements e0 <= e < e1 (their state variables
    ``statevars`` (e1 - e0, n_state): tau' in columns 0..5, eqps in ``eqps_slot``) to ``volume``
    (P,), ``centroid`` (P, 3), ``deviator`` (P, 6), ``mean`` (P,) and ``eqps_sum`` (P,). ``v``
    (m,) current element volumes (mm^3), ``volume0`` (m,) reference ones; ``p_source`` 1: the
    mean stress is the mean of the four nodal ``pressure`` (n,) MPa (tet4-anp), 0: K ln J / J
    with K = ``mat_K[elem_mat[e]]`` (MPa). Serial, in element order: the bits do not depend on
    the threads."""
    for e in range(e0, e1):
        p = part[e]
        w = v[e]
        _add_volume_and_centroid(e, p, w, x, tets, volume, centroid)
        k = e - e0
        eqps_sum[p] += w * statevars[k, eqps_slot]
        if not (w > 0.0 and w < math.inf):
            for i in range(6):
                deviator[p, i] += math.nan
            mean[p] += math.nan
            continue
        v0 = volume0[e]
        for i in range(6):
            deviator[p, i] += v0 * statevars[k, i]
        if p_source == 1:
            pm = 0.25 * (pressure[tets[e, 0]] + pressure[tets[e, 1]] + pressure[tets[e, 2]] + pressure[tets[e, 3]])
        else:
            J = w / v0
            pm = mat_K[elem_mat[e]] * math.log(J) / J
        mean[p] += w * pm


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
