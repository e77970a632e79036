"""Narrow-phase kernels of particle-particle contact (numba). Arrays and floats only.

Conventions
-----------
x, v            (n, 3) positions at t (mm) and velocities at t - dt/2 (mm/s), so that the last
                position increment is dx = dt v
tris            (k, 3) int64 outward surface triangles of the contacting parts (master facets)
slaves          (s,) int64 surface nodes of the contacting parts (slave nodes)
cand_ptr/tri    CSR slave -> candidate master triangles, built by the broad phase
k_tri           (k,) penalty stiffness of each master facet, N/mm
tri_nbr         (k, 3) int64 the facet across edge (v0 v1), (v1 v2), (v2 v0) of each facet, -1 if none
tri_local       (k, 3) int64 the slave index of each facet vertex
vt_ptr/vt_tri   CSR slave index -> facets around that node (for vertex pseudo-normals)
k_node          (s,) penalty stiffness of each slave node (the largest of its own facets'); a pair
                uses k = min(k_tri[t], k_node[i]), so that the spring is bounded by both sides' own
                mesh (LS-DYNA's SOFT=0 rule) and the stable increment has a local bound
k_at_node       (n_nodes,) the master side's stiffness at each surface node (by model node; 0 off
                the surface), or empty: with it a pair uses k = min(sum_i w_i k_at_node[facet node
                i], k_node[i]) instead, the master's stiffness interpolated at the closest point,
                continuous across the master's edges and vertices
                (``ParticleContact(master_stiffness="nodal")``); by model node so that the facet's
                corners from ``cand_vtx`` index it directly

Closest point (Ericson, Real-Time Collision Detection, 5.1.5): the point c of triangle
(a, b, c) nearest to the slave node p, with barycentric weights w (sum 1, all >= 0) and the
Voronoi region: 0 face, 1..3 edges, 4..6 vertices. The weights are continuous in p across
region boundaries.

Gap and contact normal of a slave node p with closest point c on a facet of unit outward normal
n_f, d = p - c::

    face region:          g = d . n_f,                  n = n_f
    edge/vertex region:   g = sign(d . n_p) |d|,        n = sign(d . n_p) d / |d|

n_p the pseudo-normal of the edge (sum of its two facets' normals) or of the vertex (the
facet normals around it weighted by their angles at it; Baerentzen & Aanaes 2005): with it the
sign tells inside from outside exactly for a closed surface, where the facet normal alone
misreads a node beside a convex edge as penetrating. At a face/edge boundary d is parallel to
n_f, so g and n are continuous there: a node sliding over a convex edge sees its normal turn
smoothly from one facet's normal to the next.

Pairs: one per (slave node, other part), a *slot* (``mpfem.contact.search``). Each slot keeps
the nearest candidate facet of its part (smallest |d|, ties to the lower candidate index), so a
node is never pushed twice by two adjacent facets of one part, and a node at a triple junction,
inside particle B and near particle C, feels B whatever C's distance: every slot with g < 0
acts.

Forces (g < 0, penetration): on the slave node f = k (-g) n + f_t; on the master facet's nodes
-w_i f. The reactions sum to -f exactly (sum w_i = 1), so contact conserves linear momentum to
round-off; the normal force acts along p - c and so conserves angular momentum too.

Coulomb friction with elastic stick, tangential penalty k_t = k, force f_t carried per slot
(the slip history of the pair)::

    du      = dx_p - sum_i w_i dx_i                    relative increment (mm)
    f_t^old <- |f_t^old| P_n f_t^old / |P_n f_t^old|   transported into the current tangent plane
    f_trial = f_t^old - k P_n du,                       P_n = I - n n
    limit   = mu k (-g), capped at tau_max A_s if tau_max is set (A_s: tributary area, mm^2)
    |f_trial| <= limit: stick,  f_t = f_trial
    else:               slip,   f_t = limit f_trial / |f_trial|,
                                dissipation += limit (|f_trial| - limit) / k  (mJ, >= 0)

f_t is reset to zero when the pair leaves contact (g >= 0); sliding across facets of the same
part stays in the same slot and carries it over (transported as above).

Initial overlaps: a pair that penetrates before the first step may have its normal spring
ramped, k_n = (1 - r c) k with c = 1 for such a pair (0 otherwise) and a relief r that the
solver lets fall from 1 to 0; the pair stays in contact while the spring grows, so it is pushed
out smoothly (no chatter at g = 0). Changing r at a fixed configuration changes the stored
energy: the work of the ramp on the bodies (ALLWK of the contact term) over an increment is
(k_n - k_n_prev) (g^2 + g_prev^2) / 4 (g < 0 parts only), the trapezoid in the gap that
matches the central-difference update of the bodies to second order. The friction spring
k_t stays k.

Stored energy (ALLCE) of an active pair: k_n g^2 / 2 + |f_t|^2 / (2 k).

Slots that cannot act (``ParticleContact(narrow_phase="active")``): between two broad-phase
builds a slot that was clear of its part by g_0 >= 0 at an earlier evaluation (at t_0) cannot
touch it before its nodes have moved relative to each other by g_0. With u_i = x_i - x_ref_i the
displacement of contact node i since the build, split per part P into the mean shift s_P and the
largest deviation e_P = max |u_i - s_P| over P's contact nodes, the relative displacement of the
slave node (part A) and any point of any candidate facet of part B (a convex combination of B's
contact nodes) since t_0 is at most::

    e_A(t) + e_A(t_0) + e_B(t) + e_B(t_0) + |r(t) - r(t_0)|,   r = s_A - s_B

and the distance to the nearest candidate facet moves by no more (it is 1-Lipschitz in the
relative positions). The slot is skipped while g_0 - e_A(t_0) - e_B(t_0) (``p_clear``) minus
e_A(t) + e_B(t) + |r(t) - r(t_0)| (r(t_0) is ``p_rel``) stays above a round-off margin: it is
still clear of B, so it has no force and no energy. Its nearest facet, weights and spring (the
row sums of ``scatter``) stay those of its last evaluation; an acting slot is evaluated at every
step. Taking out each part's mean shift matters: the parts of a compaction travel together much
farther between builds than they move against each other.

Determinism: the pair kernel is slave-parallel and writes only its own slots of the pair
buffers (p_tri, p_w, p_f, ...). ``scatter`` is part-parallel: a slot adds to the nodes of two
parts (its slave node's, its facet's), and part P's thread adds only to P's nodes, walking the
slots that touch P in increasing slot order (``part_slot_lists``), so every node receives the
additions of a serial pass over the slots in the serial pass's order; the energies are summed
serially in slot order. ``part_motion`` sums each part's nodes in slave order, one part per
loop index. A run gives the same bits on any number of threads, and the same bits as the serial
scatter before session 7.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numba import prange


@nb.njit(cache=True, inline="always")
def coulomb_return(tx, ty, tz, limit, k):
    """Coulomb return map of an elastic-stick tangential force: the trial force (tx, ty, tz)
    (N) is kept if |t| <= limit (stick), else scaled back to the limit (slip); returns the force
    and the dissipation of the slip, limit (|t| - limit) / k (mJ), k the tangential stiffness."""
    tmag = math.sqrt(tx * tx + ty * ty + tz * tz)
    if tmag <= limit:
        return tx, ty, tz, 0.0
    s = limit / tmag
    return tx * s, ty * s, tz * s, limit * (tmag - limit) / k


@nb.njit(cache=True, inline="always")
def closest_point(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point of triangle abc to p: returns (wa, wb, wc, region)."""
    # kept: the Voronoi-region tests for a, b, c and the edges repeat in shape on purpose (Ericson's
    # branch order, straight-line in the inner contact loop); a shared helper would blur which is which
    abx = bx - ax
    aby = by - ay
    abz = bz - az
    acx = cx - ax
    acy = cy - ay
    acz = cz - az
    apx = px - ax
    apy = py - ay
    apz = pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return 1.0, 0.0, 0.0, 4
    bpx = px - bx
    bpy = py - by
    bpz = pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return 0.0, 1.0, 0.0, 5
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)
        return 1.0 - t, t, 0.0, 1
    cpx = px - cx
    cpy = py - cy
    cpz = pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return 0.0, 0.0, 1.0, 6
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)
        return 1.0 - t, 0.0, t, 3
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return 0.0, 1.0 - t, t, 2
    denom = 1.0 / (va + vb + vc)
    v_ = vb * denom
    w_ = vc * denom
    return 1.0 - v_ - w_, v_, w_, 0


@nb.njit(cache=True, inline="always")
def _unit_normal(x, tris, t):
    return _corner_normal(x, tris[t, 0], tris[t, 1], tris[t, 2])


@nb.njit(cache=True, inline="always")
def _corner_normal(x, i0, i1, i2):
    """Unit normal (x1 - x0) x (x2 - x0) / |.| of the facet with corners i0, i1, i2."""
    e1x = x[i1, 0] - x[i0, 0]
    e1y = x[i1, 1] - x[i0, 1]
    e1z = x[i1, 2] - x[i0, 2]
    e2x = x[i2, 0] - x[i0, 0]
    e2y = x[i2, 1] - x[i0, 1]
    e2z = x[i2, 2] - x[i0, 2]
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
    return nx / nn, ny / nn, nz / nn


@nb.njit(cache=True)
def _vertex_pseudo_normal(x, tris, vt_ptr, vt_tri, tri_local, sv):
    """Angle-weighted normal of the facets around slave index sv (not normalised)."""
    px = 0.0
    py = 0.0
    pz = 0.0
    for q in range(vt_ptr[sv], vt_ptr[sv + 1]):
        t = vt_tri[q]
        j = 0
        for m in range(3):
            if tri_local[t, m] == sv:
                j = m
        a = tris[t, j]
        b = tris[t, (j + 1) % 3]
        c = tris[t, (j + 2) % 3]
        ux = x[b, 0] - x[a, 0]
        uy = x[b, 1] - x[a, 1]
        uz = x[b, 2] - x[a, 2]
        wx = x[c, 0] - x[a, 0]
        wy = x[c, 1] - x[a, 1]
        wz = x[c, 2] - x[a, 2]
        uu = ux * ux + uy * uy + uz * uz
        ww = wx * wx + wy * wy + wz * wz
        cosang = (ux * wx + uy * wy + uz * wz) / math.sqrt(uu * ww)
        ang = math.acos(min(1.0, max(-1.0, cosang)))
        nx, ny, nz = _unit_normal(x, tris, t)
        px += ang * nx
        py += ang * ny
        pz += ang * nz
    return px, py, pz


@nb.njit(cache=True, inline="always")
def _nearest(i, a, x, tris, tri_nbr, tri_local, vt_ptr, vt_tri, cand_ptr, cand_tri, cand_vtx):
    """Nearest candidate facet of slave node a: (tri, its corners i0, i1, i2, wa, wb, wc, gap, nx,
    ny, nz); tri -1 if none. The candidates' corners come from cand_vtx (tris[cand_tri], read in
    candidate order)."""
    px = x[a, 0]
    py = x[a, 1]
    pz = x[a, 2]
    best = -1
    best_q = -1
    bd2 = math.inf
    bwa = 0.0
    bwb = 0.0
    bwc = 0.0
    breg = 0
    for q in range(cand_ptr[i], cand_ptr[i + 1]):
        t = cand_tri[q]
        i0 = cand_vtx[q, 0]
        i1 = cand_vtx[q, 1]
        i2 = cand_vtx[q, 2]
        wa, wb, wc, reg = closest_point(px, py, pz, x[i0, 0], x[i0, 1], x[i0, 2], x[i1, 0], x[i1, 1], x[i1, 2],
                                        x[i2, 0], x[i2, 1], x[i2, 2])
        dx = px - (wa * x[i0, 0] + wb * x[i1, 0] + wc * x[i2, 0])
        dy = py - (wa * x[i0, 1] + wb * x[i1, 1] + wc * x[i2, 1])
        dz = pz - (wa * x[i0, 2] + wb * x[i1, 2] + wc * x[i2, 2])
        d2 = dx * dx + dy * dy + dz * dz
        if d2 < bd2:
            bd2 = d2
            best = t
            best_q = q
            bwa = wa
            bwb = wb
            bwc = wc
            breg = reg
    if best < 0:
        return -1, -1, -1, -1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    i0 = cand_vtx[best_q, 0]
    i1 = cand_vtx[best_q, 1]
    i2 = cand_vtx[best_q, 2]
    nx, ny, nz = _corner_normal(x, i0, i1, i2)
    dx = px - (bwa * x[i0, 0] + bwb * x[i1, 0] + bwc * x[i2, 0])
    dy = py - (bwa * x[i0, 1] + bwb * x[i1, 1] + bwc * x[i2, 1])
    dz = pz - (bwa * x[i0, 2] + bwb * x[i1, 2] + bwc * x[i2, 2])
    if breg == 0:
        return best, i0, i1, i2, bwa, bwb, bwc, dx * nx + dy * ny + dz * nz, nx, ny, nz
    dist = math.sqrt(bd2)
    if dist == 0.0:
        return best, i0, i1, i2, bwa, bwb, bwc, 0.0, nx, ny, nz
    if breg <= 3:
        qx = nx
        qy = ny
        qz = nz
        nb_ = tri_nbr[best, breg - 1]
        if nb_ >= 0:
            mx, my, mz = _unit_normal(x, tris, nb_)
            qx += mx
            qy += my
            qz += mz
    else:
        qx, qy, qz = _vertex_pseudo_normal(x, tris, vt_ptr, vt_tri, tri_local, tri_local[best, breg - 4])
    s = 1.0 if dx * qx + dy * qy + dz * qz >= 0.0 else -1.0
    return best, i0, i1, i2, bwa, bwb, bwc, s * dist, s * dx / dist, s * dy / dist, s * dz / dist


@nb.njit(cache=True, parallel=True)
def pair_forces(slaves, x, v, dt, tris, tri_nbr, tri_local, vt_ptr, vt_tri, slot_ptr, slot_cand_ptr, cand_tri,
                cand_vtx, k_tri, k_node, mu, tau_max, area, relief, relief_prev, hist, p_near, p_tri, p_w, p_f, p_fn, p_g,
                p_k, p_e, p_d, p_dw, k_at_node, slave_part, slot_part, part_shift, part_spread, p_clear, p_rel, p_eval,
                margin, master_pos, m_node, m_val):
    """Penalty (+ Coulomb friction if mu > 0) forces of every pair slot into the slot buffers.

    Slave-parallel; slave i writes only its slots j in slot_ptr[i]..slot_ptr[i + 1]. hist (n, 4)
    per slot: the tangential force (columns 0-2, N; the slip history), the initial-overlap
    flag c (column 3: 1 for a pair that penetrated at the start) and the gap of the previous
    call (column 4, mm), so that the normal spring is
    k_n = (1 - relief c) k. Outputs per slot: p_near (the nearest facet, -1 if none), p_w (its
    weights) and p_k (the full spring k, N/mm) whatever the gap; p_tri (the facet if the pair
    acts, g < 0, else -1), p_f (force on the slave node, N), p_fn (normal force, N), p_g (gap g,
    mm, whatever the sign), p_e (stored energy, mJ), p_d (slip dissipation, mJ), p_dw (work of the spring's change
    relief_prev -> relief at the current gap, mJ).
    tau_max <= 0: no shear-traction cap. k_at_node empty: the master's stiffness is its facet's
    k_tri[t]; else the closest point's interpolation of k_at_node (module docstring).

    Active slots only (p_clear not empty; "Slots that cannot act" in the module docstring): a slot
    whose clearance bound (p_clear, p_rel against the parts' motion part_shift, part_spread from
    ``part_motion``; slave_part of each slave, slot_part of each slot) exceeds ``margin`` (mm) is
    skipped: its outputs stay those of its last evaluation (p_dw 0) and p_eval[j] = 0; an evaluated
    slot gets p_eval[j] = 1 and, if it does not act, its new bound. p_clear empty: every slot.

    Master records (for ``scatter``'s master side, read there in sequence): an evaluated slot j
    also writes row m = master_pos[j] (``master_order``) of m_node (int32: the nearest facet's
    nodes tris[p_near[j]], -1 for none, then 1 if the slot acts, else 0) and m_val (k, w_0..w_2,
    f_x..f_z), each field when and as it writes p_near, p_tri, p_k, p_w, p_f, so that the
    records are at all times what ``master_records`` makes from those.
    """
    nodal = k_at_node.shape[0] > 0
    skipping = p_clear.shape[0] > 0
    for i in prange(slaves.shape[0]):
        a = slaves[i]
        sa = slave_part[i]
        for j in range(slot_ptr[i], slot_ptr[i + 1]):
            if skipping:
                sb = slot_part[j]
                rx = part_shift[sa, 0] - part_shift[sb, 0] - p_rel[j, 0]
                ry = part_shift[sa, 1] - part_shift[sb, 1] - p_rel[j, 1]
                rz = part_shift[sa, 2] - part_shift[sb, 2] - p_rel[j, 2]
                if p_clear[j] - part_spread[sa] - part_spread[sb] - math.sqrt(rx * rx + ry * ry + rz * rz) > margin:
                    p_dw[j] = 0.0
                    p_eval[j] = 0
                    continue
                p_eval[j] = 1
            t, i0, i1, i2, wa, wb, wc, g, nx, ny, nz = _nearest(j, a, x, tris, tri_nbr, tri_local, vt_ptr, vt_tri,
                                                    slot_cand_ptr, cand_tri, cand_vtx)
            if skipping:
                p_clear[j] = -math.inf
                if t >= 0 and g >= 0.0:  # clear of part sb: the bound of clearance g at the parts' motion now
                    sb = slot_part[j]
                    p_clear[j] = g - part_spread[sa] - part_spread[sb]
                    for d in range(3):
                        p_rel[j, d] = part_shift[sa, d] - part_shift[sb, d]
            p_g[j] = g
            p_dw[j] = 0.0
            p_near[j] = t
            m = master_pos[j]
            m_node[m, 0] = i0  # -1 without a facet (_nearest)
            m_node[m, 1] = i1
            m_node[m, 2] = i2
            k = 0.0
            kn = 0.0
            if t >= 0:
                if nodal:
                    km = wa * k_at_node[i0] + wb * k_at_node[i1] + wc * k_at_node[i2]
                else:
                    km = k_tri[t]
                k = min(km, k_node[i])
                p_k[j] = k
                p_w[j, 0] = wa
                p_w[j, 1] = wb
                p_w[j, 2] = wc
                m_val[m, 0] = k
                m_val[m, 1] = wa
                m_val[m, 2] = wb
                m_val[m, 3] = wc
                kn = k * (1.0 - relief * hist[j, 3])
                if relief != relief_prev and hist[j, 3] != 0.0:
                    gp = hist[j, 4]
                    p_dw[j] = 0.25 * (kn - k * (1.0 - relief_prev * hist[j, 3])) * (min(g, 0.0) ** 2
                                                                                   + min(gp, 0.0) ** 2)
                hist[j, 4] = g
            if t < 0 or g >= 0.0:
                p_tri[j] = -1
                m_node[m, 3] = 0
                p_e[j] = 0.0
                p_d[j] = 0.0
                hist[j, 0] = 0.0
                hist[j, 1] = 0.0
                hist[j, 2] = 0.0
                continue
            fn = -kn * g
            tx = 0.0
            ty = 0.0
            tz = 0.0
            d = 0.0
            if mu > 0.0:
                dux = dt * (v[a, 0] - wa * v[i0, 0] - wb * v[i1, 0] - wc * v[i2, 0])
                duy = dt * (v[a, 1] - wa * v[i0, 1] - wb * v[i1, 1] - wc * v[i2, 1])
                duz = dt * (v[a, 2] - wa * v[i0, 2] - wb * v[i1, 2] - wc * v[i2, 2])
                dun = dux * nx + duy * ny + duz * nz
                dux -= dun * nx
                duy -= dun * ny
                duz -= dun * nz
                ox = hist[j, 0]
                oy = hist[j, 1]
                oz = hist[j, 2]
                old = math.sqrt(ox * ox + oy * oy + oz * oz)
                on = ox * nx + oy * ny + oz * nz
                ox -= on * nx
                oy -= on * ny
                oz -= on * nz
                new = math.sqrt(ox * ox + oy * oy + oz * oz)
                if new > 0.0:
                    r = old / new
                    ox *= r
                    oy *= r
                    oz *= r
                limit = mu * fn
                if tau_max > 0.0:
                    cap = tau_max * area[i]
                    if cap < limit:
                        limit = cap
                tx, ty, tz, d = coulomb_return(ox - k * dux, oy - k * duy, oz - k * duz, limit, k)
                hist[j, 0] = tx
                hist[j, 1] = ty
                hist[j, 2] = tz
            p_tri[j] = t
            m_node[m, 3] = 1
            fx = fn * nx + tx
            fy = fn * ny + ty
            fz = fn * nz + tz
            p_f[j, 0] = fx
            p_f[j, 1] = fy
            p_f[j, 2] = fz
            m_val[m, 4] = fx
            m_val[m, 5] = fy
            m_val[m, 6] = fz
            p_fn[j] = fn
            p_e[j] = 0.5 * kn * g * g + 0.5 * (tx * tx + ty * ty + tz * tz) / k
            p_d[j] = d


@nb.njit(cache=True)
def part_slot_lists(slot_ptr, slot_part, slave_part, n_parts):
    """The slots that add to each part's nodes, for the part-parallel ``scatter``.

    Slot j adds to two parts' nodes: its slave node's (part slave_part[i], "slave side") and its
    facet's (part slot_part[j], "master side"), never the same part. Returns (slot_slave (n,) the
    slave index of each slot, part_slot_ptr (n_parts + 1,), part_slot (2 n,)): CSR part -> entries
    2 j (the part is slot j's slave side) or 2 j + 1 (its master side), in increasing j within
    each part. A counting sort, serial, O(n); done once per broad-phase build (``_relayout``).
    """
    s = slot_ptr.shape[0] - 1
    n = slot_part.shape[0]
    slot_slave = np.empty(n, dtype=np.int64)
    part_slot_ptr = np.zeros(n_parts + 1, dtype=np.int64)
    for i in range(s):
        for j in range(slot_ptr[i], slot_ptr[i + 1]):
            slot_slave[j] = i
            part_slot_ptr[slave_part[i] + 1] += 1
            part_slot_ptr[slot_part[j] + 1] += 1
    for p in range(n_parts):
        part_slot_ptr[p + 1] += part_slot_ptr[p]
    fill = part_slot_ptr[:n_parts].copy()
    part_slot = np.empty(2 * n, dtype=np.int64)
    for j in range(n):
        p = slave_part[slot_slave[j]]
        part_slot[fill[p]] = 2 * j
        fill[p] += 1
        p = slot_part[j]
        part_slot[fill[p]] = 2 * j + 1
        fill[p] += 1
    return slot_slave, part_slot_ptr, part_slot


@nb.njit(cache=True)
def master_order(slot_part, n_parts):
    """The order of the slots' master records: by master part (slot_part), then by slot, the
    order in which ``scatter`` walks each part's master side. Returns (part_master_ptr
    (n_parts + 1,): CSR part -> its records, master_pos (n,): the record of each slot). A
    counting sort, serial, O(n); done once per broad-phase build (``ParticleContact._resize_slots``)."""
    n = slot_part.shape[0]
    part_master_ptr = np.zeros(n_parts + 1, dtype=np.int64)
    for j in range(n):
        part_master_ptr[slot_part[j] + 1] += 1
    for p in range(n_parts):
        part_master_ptr[p + 1] += part_master_ptr[p]
    fill = part_master_ptr[:n_parts].copy()
    master_pos = np.empty(n, dtype=np.int64)
    for j in range(n):
        p = slot_part[j]
        master_pos[j] = fill[p]
        fill[p] += 1
    return part_master_ptr, master_pos


@nb.njit(cache=True)
def master_records(master_pos, tris, p_near, p_tri, p_k, p_w, p_f, m_node, m_val):
    """The master records from the slot buffers (what ``pair_forces`` writes beside them): at
    m = master_pos[j], m_node[m, 0:3] = tris[p_near[j]] (-1 without a facet), m_node[m, 3] = 1 if
    p_tri[j] >= 0 (acting) else 0, m_val[m] = (p_k[j], p_w[j, :], p_f[j, :]). For a state
    restored from a checkpoint (checkpoints do not carry the records)."""
    for j in range(master_pos.shape[0]):
        m = master_pos[j]
        tn = p_near[j]
        m_node[m, 3] = 1 if p_tri[j] >= 0 else 0
        m_val[m, 0] = p_k[j]
        for c in range(3):
            m_node[m, c] = tris[tn, c] if tn >= 0 else -1
            m_val[m, 1 + c] = p_w[j, c]
            m_val[m, 4 + c] = p_f[j, c]


@nb.njit(cache=True, parallel=True)
def scatter(slaves, node_slave, tri_size, part_slave_ptr, part_slave, slot_slave, part_slot_ptr, part_slot,
            part_master_ptr, m_node, m_val, p_near, p_tri, p_f, p_g, p_k, p_e, p_d, p_dw, force, row, row_used):
    """Add the slot forces to the nodes and sum the row sums of the springs of every slot on every
    contact node (slave index), acting or not (a slot is a pair that may close before the next
    broad-phase rebuild): 2 k on the slave node, 2 w_i k on node i of its nearest facet (the
    pair's stiffness k b b^T, b = (1, -w_0, -w_1, -w_2), has these absolute row sums;
    sum w_i = 1). Forces: f on the slave node, -w_i f on node i of the acting facet.

    Part-parallel and deterministic, one parallel loop: part P's thread clears the rows of P's
    nodes (part_slave_ptr, part_slave: CSR part -> slave indices), walks P's entries of
    ``part_slot`` (``part_slot_lists``) in increasing slot order adding only to P's nodes (the
    slave node on P's slave side, the facet's nodes on its master side), then counts P's grown
    rows. Every node belongs to one part, so each node receives the additions of a serial pass
    in slot order, in that order: the same bits on any number of threads. Stored energy,
    dissipation and offset work are summed in a serial pass in slot order, one more iteration of
    the parallel loop (beside the parts' walks on 2 threads); the counts and maxima are order-free.

    Memory: the slave side reads the slot buffers (p_near, p_tri, p_f, p_g, p_k) of P's own
    slaves' slots, in sequence; the master side reads P's master records (m_node, m_val from
    ``pair_forces``, from part_master_ptr[P] on, ``master_order``) in sequence too, not the slot
    buffers of slots spread over the neighbours' slaves nor the facets' rows of tris, tri_local;
    a facet node's row is at node_slave[node] (model node -> slave index, -1 off the surface),
    P's own few nodes.

    Returns (stored energy mJ, slip dissipation mJ, offset work mJ, active slots, deepest
    penetration into any other part mm, deepest penetration over the facet's mean edge, number
    of nodes whose row sum exceeds row_used).
    """
    n_parts = part_slot_ptr.shape[0] - 1
    part_active = np.zeros(n_parts, dtype=np.int64)
    part_pen = np.zeros(n_parts)
    part_frac = np.zeros(n_parts)
    part_grown = np.zeros(n_parts, dtype=np.int64)
    sums = np.zeros(3)  # stored energy, dissipation, offset work
    for p in prange(n_parts + 1):  # the parts' walks, and the serial energy pass as one more iteration
        if p == n_parts:
            e_sum = 0.0
            d_sum = 0.0
            w_sum = 0.0
            for j in range(slot_slave.shape[0]):
                w_sum += p_dw[j]
                if p_tri[j] >= 0:
                    e_sum += p_e[j]
                    d_sum += p_d[j]
            sums[0] = e_sum
            sums[1] = d_sum
            sums[2] = w_sum
        else:
            for q in range(part_slave_ptr[p], part_slave_ptr[p + 1]):
                row[part_slave[q]] = 0.0
            acting = 0
            deepest = 0.0
            deepest_frac = 0.0
            m = part_master_ptr[p]  # P's next master record
            for q in range(part_slot_ptr[p], part_slot_ptr[p + 1]):
                if part_slot[q] % 2 == 0:  # slave side: slot j's slave node is in part p
                    j = part_slot[q] // 2
                    i = slot_slave[j]
                    g = -p_g[j]
                    if g > deepest:
                        deepest = g
                    if p_near[j] >= 0:
                        row[i] += 2.0 * p_k[j]
                    t = p_tri[j]
                    if t < 0:
                        continue
                    a = slaves[i]
                    force[a, 0] += p_f[j, 0]
                    force[a, 1] += p_f[j, 1]
                    force[a, 2] += p_f[j, 2]
                    acting += 1
                    r = g / tri_size[t]
                    if r > deepest_frac:
                        deepest_frac = r
                else:  # master side: the slot's facet is in part p, its record is m
                    if m_node[m, 0] >= 0:  # a nearest facet: its springs
                        k = m_val[m, 0]
                        for c in range(3):
                            row[node_slave[m_node[m, c]]] += 2.0 * m_val[m, 1 + c] * k
                    if m_node[m, 3] != 0:  # acting (on its nearest facet): its forces
                        fx = m_val[m, 4]
                        fy = m_val[m, 5]
                        fz = m_val[m, 6]
                        for c in range(3):
                            b = m_node[m, c]
                            w = m_val[m, 1 + c]
                            force[b, 0] -= w * fx
                            force[b, 1] -= w * fy
                            force[b, 2] -= w * fz
                    m += 1
            grown_rows = 0
            for q in range(part_slave_ptr[p], part_slave_ptr[p + 1]):
                i = part_slave[q]
                if row[i] > row_used[i]:
                    grown_rows += 1
            part_active[p] = acting
            part_pen[p] = deepest
            part_frac[p] = deepest_frac
            part_grown[p] = grown_rows
    energy = sums[0]
    dissipation = sums[1]
    work = sums[2]
    n_active = 0
    pen = 0.0
    frac = 0.0
    grown = 0
    for p in range(n_parts):
        n_active += part_active[p]
        pen = max(pen, part_pen[p])
        frac = max(frac, part_frac[p])
        grown += part_grown[p]
    return energy, dissipation, work, n_active, pen, frac, grown


@nb.njit(cache=True)
def carry_slots(old_ptr, old_part, old_hist, new_ptr, new_part, new_hist):
    """Copy the history rows of the slots (slave, part) that exist in both layouts (zero for
    the new ones): the slip history and initial-overlap flags survive a broad-phase rebuild."""
    for i in range(new_ptr.shape[0] - 1):
        for j in range(new_ptr[i], new_ptr[i + 1]):
            for c in range(new_hist.shape[1]):
                new_hist[j, c] = 0.0
            for q in range(old_ptr[i], old_ptr[i + 1]):
                if old_part[q] == new_part[j]:
                    for c in range(new_hist.shape[1]):
                        new_hist[j, c] = old_hist[q, c]


#: Nodes per block of the block-parallel node passes (``max_displacement2`` here,
#: ``solver.contact_mass.grow_masses``): large enough that a block's scheduling cost is nothing
#: against its work (~4,096 node visits), small enough for many blocks per thread at 1,000 particles.
BLOCK_NODES = 4096


@nb.njit(cache=True, parallel=True)
def max_displacement2(nodes, x, x_ref):
    """Largest squared displacement |x[nodes[i]] - x_ref[i]|^2 (mm^2). Block-parallel: each block
    of BLOCK_NODES nodes its own maximum, then the largest of those (a maximum: any order gives
    the same bits)."""
    n = nodes.shape[0]
    n_blocks = (n + BLOCK_NODES - 1) // BLOCK_NODES
    block_max = np.zeros(n_blocks)
    for blk in prange(n_blocks):
        m = 0.0
        for i in range(blk * BLOCK_NODES, min(n, (blk + 1) * BLOCK_NODES)):
            a = nodes[i]
            dx = x[a, 0] - x_ref[i, 0]
            dy = x[a, 1] - x_ref[i, 1]
            dz = x[a, 2] - x_ref[i, 2]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 > m:
                m = d2
        block_max[blk] = m
    m = 0.0
    for blk in range(n_blocks):
        if block_max[blk] > m:
            m = block_max[blk]
    return m


@nb.njit(cache=True, parallel=True)
def part_motion(part_slave_ptr, part_slave, slaves, x, x_ref, part_shift, part_spread):
    """The motion of each part's contact nodes since the broad phase's build (x_ref, slave-indexed):
    part_shift[P] (mm, 3) the mean displacement u_i = x_i - x_ref_i of part P's contact nodes,
    part_spread[P] (mm) the largest |u_i - part_shift[P]| over them (zero for a part without any).
    part_slave_ptr (P + 1,), part_slave: CSR part -> its slave indices in increasing order.
    Part-parallel; each part's sum runs over its nodes in slave order (the same bits on any
    thread count)."""
    for p in prange(part_shift.shape[0]):
        count = 0.0
        sx = 0.0
        sy = 0.0
        sz = 0.0
        for q in range(part_slave_ptr[p], part_slave_ptr[p + 1]):
            i = part_slave[q]
            a = slaves[i]
            count += 1.0
            sx += x[a, 0] - x_ref[i, 0]
            sy += x[a, 1] - x_ref[i, 1]
            sz += x[a, 2] - x_ref[i, 2]
        if count > 0.0:
            sx /= count
            sy /= count
            sz /= count
        part_shift[p, 0] = sx
        part_shift[p, 1] = sy
        part_shift[p, 2] = sz
        spread = 0.0
        for q in range(part_slave_ptr[p], part_slave_ptr[p + 1]):
            i = part_slave[q]
            a = slaves[i]
            ux = x[a, 0] - x_ref[i, 0] - sx
            uy = x[a, 1] - x_ref[i, 1] - sy
            uz = x[a, 2] - x_ref[i, 2] - sz
            dev = math.sqrt(ux * ux + uy * uy + uz * uz)
            if dev > spread:
                spread = dev
        part_spread[p] = spread
