"""Hot kernels of the explicit step (numba). Arrays and floats only; no allocation inside.

Conventions
-----------
x, v        (n_nodes, 3) current positions (mm) and half-step velocities (mm/s)
tets        (n_tets, 4) int64, positively oriented
fe          (n_tets, 4, 3) element internal (resisting) forces, N — gathered per node afterwards
elem_dt     (n_tets,) stable time increment of each element at the current configuration, s;
            set to -1 for an inverted (J <= 0) or non-finite element, which the solver reports
w_visc      (n_tets,) cumulative bulk-viscosity dissipation, mJ
statevars   (n_group_tets, 8) J2 state: deviatoric Kirchhoff stress (6, MPa), eqps, plastic
            dissipation per element (mJ)

Element (linear tetrahedron), with d_i = x_i - x_0 and 6v = d1 . (d2 x d3)::

    grad N_1 = (d2 x d3) / 6v,  grad N_2 = (d3 x d1) / 6v,  grad N_3 = (d1 x d2) / 6v,
    grad N_0 = -(grad N_1 + grad N_2 + grad N_3)
    f_a = v sigma grad N_a                 (internal force on node a)
    shortest altitude L = 1 / max_a |grad N_a|

Volumetric law (every material): Cauchy mean stress p = K ln J / J, J = v / V0. The plain tet
("tet4") evaluates it per element; the averaged-nodal-pressure tet ("tet4-anp", Bonet & Burton
1998) evaluates it at nodes, J_a = sum_e v_e / sum_e V0_e over the elements around node a, and
uses the mean of the four nodal pressures in the element — the energy-consistent variant: the
stored energy sum_a (V0_a / 4) K (ln J_a)^2 / 2 has exactly these nodal forces.

Bulk viscosity (Abaqus/Explicit form), with eps_vol_rate = tr(D)::

    sigma_bv = rho L eps_vol_rate (b1 c_d + b2^2 L max(0, -eps_vol_rate))
    dt_e     = L / c_d (sqrt(1 + xi^2) - xi),  xi = b1 + b2^2 L max(0, -eps_vol_rate) / c_d

rho is the (mass-scaled) element density, c_d = sqrt((K + 4 mu / 3) / rho).
"""

from __future__ import annotations

import math

import numba as nb
from numba import prange

import numpy as np

from mpfem.material._kernels import hughes_winget_rotated, return_map

SQRT_3_2 = math.sqrt(1.5)

#: Compile options of the per-step (element- and node-parallel) kernels; the inline helpers
#: below are compiled into them with these options. ``error_model="numpy"``: a float division
#: by zero gives inf/nan instead of a Python exception, so divisions carry no zero test (every
#: division here is guarded or has a non-zero divisor by construction, and inverted or
#: non-finite elements are caught by the J test). ``fastmath={"contract"}``: fused multiply-add
#: only (-10 % of the J2 element time, measured) — no reassociation, no finite-math
#: assumptions, so the NaN/inverted-element tests keep working, and the same code runs on every
#: element, so 1 and N threads still give the same bits.
HOT_LOOP = {"cache": True, "parallel": True, "error_model": "numpy", "fastmath": {"contract"}}


@nb.njit(cache=True, inline="always")
def _volume6(x, n0, n1, n2, n3):
    """6v = d1 . (d2 x d3) of one tet."""
    x0x = x[n0, 0]
    x0y = x[n0, 1]
    x0z = x[n0, 2]
    ax = x[n1, 0] - x0x
    ay = x[n1, 1] - x0y
    az = x[n1, 2] - x0z
    bx = x[n2, 0] - x0x
    by = x[n2, 1] - x0y
    bz = x[n2, 2] - x0z
    cx = x[n3, 0] - x0x
    cy = x[n3, 1] - x0y
    cz = x[n3, 2] - x0z
    return ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)


@nb.njit(cache=True, inline="always")
def _viscosity_and_dt_g(vol_rate, rho, m_dil, b1, b2, g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z,
                        g3x, g3y, g3z):
    """Bulk-viscosity mean stress (MPa) and the element's stable increment (s) from the current
    gradients, with one square root for both L and c_d: with g2 = max_a |grad N_a|^2 = 1 / L^2,
    c_d / L = sqrt(m_dil g2 / rho), and (see the module docstring)

        sigma_bv = rho vol_rate (b1 c_d / L + b2^2 max(0, -vol_rate)) / g2
        xi = b1 + b2^2 max(0, -vol_rate) L / c_d,  dt_e = L / c_d (sqrt(1 + xi^2) - xi)
    """
    g2 = max(g0x * g0x + g0y * g0y + g0z * g0z, g1x * g1x + g1y * g1y + g1z * g1z,
             g2x * g2x + g2y * g2y + g2z * g2z, g3x * g3x + g3y * g3y + g3z * g3z)
    cd_over_l = math.sqrt(m_dil * g2 / rho)
    l_over_cd = 1.0 / cd_over_l
    comp = max(0.0, -vol_rate)
    sigma_bv = rho * vol_rate * (b1 * cd_over_l + b2 * b2 * comp) / g2
    xi = b1 + b2 * b2 * comp * l_over_cd
    dt_e = l_over_cd * (math.sqrt(1.0 + xi * xi) - xi)
    return sigma_bv, dt_e


@nb.njit(cache=True, inline="always")
def _store_forces(fe, e, vol, s00, s11, s22, s01, s12, s20,
                  g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z):
    fe[e, 0, 0] = vol * (s00 * g0x + s01 * g0y + s20 * g0z)
    fe[e, 0, 1] = vol * (s01 * g0x + s11 * g0y + s12 * g0z)
    fe[e, 0, 2] = vol * (s20 * g0x + s12 * g0y + s22 * g0z)
    fe[e, 1, 0] = vol * (s00 * g1x + s01 * g1y + s20 * g1z)
    fe[e, 1, 1] = vol * (s01 * g1x + s11 * g1y + s12 * g1z)
    fe[e, 1, 2] = vol * (s20 * g1x + s12 * g1y + s22 * g1z)
    fe[e, 2, 0] = vol * (s00 * g2x + s01 * g2y + s20 * g2z)
    fe[e, 2, 1] = vol * (s01 * g2x + s11 * g2y + s12 * g2z)
    fe[e, 2, 2] = vol * (s20 * g2x + s12 * g2y + s22 * g2z)
    fe[e, 3, 0] = vol * (s00 * g3x + s01 * g3y + s20 * g3z)
    fe[e, 3, 1] = vol * (s01 * g3x + s11 * g3y + s12 * g3z)
    fe[e, 3, 2] = vol * (s20 * g3x + s12 * g3y + s22 * g3z)


@nb.njit(cache=True, inline="always")
def _zero_element(fe, elem_dt, e):
    for a in range(4):
        for i in range(3):
            fe[e, a, i] = 0.0
    elem_dt[e] = -1.0


@nb.njit(cache=True, inline="always")
def _j2_element(e, k, tets, x, v, dt, inv_dt, volume0, elem_mat, mat_K, mat_mu, hard_eps, hard_sig, hard_n,
                hard_final, elem_rho, b1, b2, p_source, pressure, statevars, fe, elem_dt, w_visc):
    """J2 update and internal forces of element e (state row k). ``p_source``: 0 element
    pressure, 1 the mean of the nodal pressures in ``pressure``.

    Every 3x3 quantity lives in scalars: the node data are loaded once, the state row is read
    once and written once. The incremental displacement gradient w.r.t. the mid-step
    configuration is G = dt sum_a v_a (x) grad_mid N_a = dt (dV) cof(D_mid)^T / det(D_mid), with
    dV the velocity differences v_i - v_0 along the edges and cof the cofactors (the same
    cross products as the current gradients, on x - dt/2 v).
    """
    n0 = tets[e, 0]
    n1 = tets[e, 1]
    n2 = tets[e, 2]
    n3 = tets[e, 3]
    x0x = x[n0, 0]
    x0y = x[n0, 1]
    x0z = x[n0, 2]
    ax = x[n1, 0] - x0x
    ay = x[n1, 1] - x0y
    az = x[n1, 2] - x0z
    bx = x[n2, 0] - x0x
    by = x[n2, 1] - x0y
    bz = x[n2, 2] - x0z
    cx = x[n3, 0] - x0x
    cy = x[n3, 1] - x0y
    cz = x[n3, 2] - x0z
    v0x = v[n0, 0]
    v0y = v[n0, 1]
    v0z = v[n0, 2]
    u1x = v[n1, 0] - v0x
    u1y = v[n1, 1] - v0y
    u1z = v[n1, 2] - v0z
    u2x = v[n2, 0] - v0x
    u2y = v[n2, 1] - v0y
    u2z = v[n2, 2] - v0z
    u3x = v[n3, 0] - v0x
    u3y = v[n3, 1] - v0y
    u3z = v[n3, 2] - v0z
    # current gradients (b x c, c x a, a x b) / 6v
    g1x = by * cz - bz * cy
    g1y = bz * cx - bx * cz
    g1z = bx * cy - by * cx
    g2x = cy * az - cz * ay
    g2y = cz * ax - cx * az
    g2z = cx * ay - cy * ax
    g3x = ay * bz - az * by
    g3y = az * bx - ax * bz
    g3z = ax * by - ay * bx
    vol6 = ax * g1x + ay * g1y + az * g1z
    V0 = volume0[e]
    J = vol6 / (6.0 * V0)
    if not (J > 0.0 and J < math.inf):
        _zero_element(fe, elem_dt, e)
        return
    inv = 1.0 / vol6
    g1x *= inv
    g1y *= inv
    g1z *= inv
    g2x *= inv
    g2y *= inv
    g2z *= inv
    g3x *= inv
    g3y *= inv
    g3z *= inv
    g0x = -(g1x + g2x + g3x)
    g0y = -(g1y + g2y + g3y)
    g0z = -(g1z + g2z + g3z)
    # mid-step edges x - dt/2 v and their cofactors
    hdt = 0.5 * dt
    max_ = ax - hdt * u1x
    may = ay - hdt * u1y
    maz = az - hdt * u1z
    mbx = bx - hdt * u2x
    mby = by - hdt * u2y
    mbz = bz - hdt * u2z
    mcx = cx - hdt * u3x
    mcy = cy - hdt * u3y
    mcz = cz - hdt * u3z
    h1x = mby * mcz - mbz * mcy
    h1y = mbz * mcx - mbx * mcz
    h1z = mbx * mcy - mby * mcx
    h2x = mcy * maz - mcz * may
    h2y = mcz * max_ - mcx * maz
    h2z = mcx * may - mcy * max_
    h3x = may * mbz - maz * mby
    h3y = maz * mbx - max_ * mbz
    h3z = max_ * mby - may * mbx
    vol6m = max_ * h1x + may * h1y + maz * h1z
    sc = dt / vol6m if vol6m != 0.0 else 0.0
    G00 = sc * (u1x * h1x + u2x * h2x + u3x * h3x)
    G01 = sc * (u1x * h1y + u2x * h2y + u3x * h3y)
    G02 = sc * (u1x * h1z + u2x * h2z + u3x * h3z)
    G10 = sc * (u1y * h1x + u2y * h2x + u3y * h3x)
    G11 = sc * (u1y * h1y + u2y * h2y + u3y * h3y)
    G12 = sc * (u1y * h1z + u2y * h2z + u3y * h3z)
    G20 = sc * (u1z * h1x + u2z * h2x + u3z * h3x)
    G21 = sc * (u1z * h1y + u2z * h2y + u3z * h3y)
    G22 = sc * (u1z * h1z + u2z * h2z + u3z * h3z)
    m = elem_mat[e]
    K = mat_K[m]
    mu = mat_mu[m]
    s0, s1, s2, s3, s4, s5 = hughes_winget_rotated(
        statevars[k, 0], statevars[k, 1], statevars[k, 2], statevars[k, 3], statevars[k, 4], statevars[k, 5],
        0.25 * (G21 - G12), 0.25 * (G02 - G20), 0.25 * (G10 - G01))
    trd = G00 + G11 + G22
    tr3 = trd * (1.0 / 3.0)
    two_mu = 2.0 * mu
    s0 += two_mu * (G00 - tr3)
    s1 += two_mu * (G11 - tr3)
    s2 += two_mu * (G22 - tr3)
    s3 += mu * (G01 + G10)
    s4 += mu * (G12 + G21)
    s5 += mu * (G20 + G02)
    ss = s0 * s0 + s1 * s1 + s2 * s2 + 2.0 * (s3 * s3 + s4 * s4 + s5 * s5)
    q = SQRT_3_2 * math.sqrt(ss)
    eps_p = statevars[k, 6]
    d, sy0 = return_map(q, eps_p, mu, hard_eps, hard_sig, m, hard_n[m], hard_final[m])
    if d > 0.0:
        three_mu_d = 3.0 * mu * d
        scale = 1.0 - three_mu_d / q
        s0 *= scale
        s1 *= scale
        s2 *= scale
        s3 *= scale
        s4 *= scale
        s5 *= scale
        # sigma_y(eps_p + d) = q - 3 mu d at the root of the return map
        statevars[k, 6] = eps_p + d
        statevars[k, 7] += 0.5 * (sy0 + (q - three_mu_d)) * d * V0
    statevars[k, 0] = s0
    statevars[k, 1] = s1
    statevars[k, 2] = s2
    statevars[k, 3] = s3
    statevars[k, 4] = s4
    statevars[k, 5] = s5
    inv_j = 6.0 * V0 * inv
    if p_source == 0:
        p = K * math.log(J) * inv_j
    else:
        p = 0.25 * (pressure[n0] + pressure[n1] + pressure[n2] + pressure[n3])
    vol = vol6 * (1.0 / 6.0)
    sigma_bv, dt_e = _viscosity_and_dt_g(trd * inv_dt, elem_rho[e] * inv_j, K + 4.0 / 3.0 * mu, b1, b2,
                                         g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z)
    w_visc[e] += vol * sigma_bv * trd
    elem_dt[e] = dt_e
    ph = p + sigma_bv
    _store_forces(fe, e, vol, s0 * inv_j + ph, s1 * inv_j + ph, s2 * inv_j + ph,
                  s3 * inv_j, s4 * inv_j, s5 * inv_j,
                  g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z)


@nb.njit(cache=True, inline="always")
def _elastic_element(e, tets, x, v, dt, inv_dt, volume0, dref_inv, elem_mat, mat_K, mat_mu, elem_rho, b1, b2,
                     p_source, pressure, fe, elem_dt, w_visc):
    """Neo-Hookean deviator (F = D D_ref^-1, tau_dev = mu dev(J^-2/3 F F^T)) and internal forces."""
    n0 = tets[e, 0]
    n1 = tets[e, 1]
    n2 = tets[e, 2]
    n3 = tets[e, 3]
    x0x = x[n0, 0]
    x0y = x[n0, 1]
    x0z = x[n0, 2]
    # columns of D are the edges d_i = x_i - x_0; F = D R with R = D_ref^-1 (row-major 3x3)
    ax = x[n1, 0] - x0x
    ay = x[n1, 1] - x0y
    az = x[n1, 2] - x0z
    bx = x[n2, 0] - x0x
    by = x[n2, 1] - x0y
    bz = x[n2, 2] - x0z
    cx = x[n3, 0] - x0x
    cy = x[n3, 1] - x0y
    cz = x[n3, 2] - x0z
    g1x = by * cz - bz * cy
    g1y = bz * cx - bx * cz
    g1z = bx * cy - by * cx
    g2x = cy * az - cz * ay
    g2y = cz * ax - cx * az
    g2z = cx * ay - cy * ax
    g3x = ay * bz - az * by
    g3y = az * bx - ax * bz
    g3z = ax * by - ay * bx
    vol6 = ax * g1x + ay * g1y + az * g1z
    V0 = volume0[e]
    J = vol6 / (6.0 * V0)
    if not (J > 0.0 and J < math.inf):
        _zero_element(fe, elem_dt, e)
        return
    inv = 1.0 / vol6
    g1x *= inv
    g1y *= inv
    g1z *= inv
    g2x *= inv
    g2y *= inv
    g2z *= inv
    g3x *= inv
    g3y *= inv
    g3z *= inv
    g0x = -(g1x + g2x + g3x)
    g0y = -(g1y + g2y + g3y)
    g0z = -(g1z + g2z + g3z)
    m = elem_mat[e]
    K = mat_K[m]
    mu = mat_mu[m]
    r0 = dref_inv[e, 0]
    r1 = dref_inv[e, 1]
    r2 = dref_inv[e, 2]
    r3 = dref_inv[e, 3]
    r4 = dref_inv[e, 4]
    r5 = dref_inv[e, 5]
    r6 = dref_inv[e, 6]
    r7 = dref_inv[e, 7]
    r8 = dref_inv[e, 8]
    F00 = ax * r0 + bx * r3 + cx * r6
    F01 = ax * r1 + bx * r4 + cx * r7
    F02 = ax * r2 + bx * r5 + cx * r8
    F10 = ay * r0 + by * r3 + cy * r6
    F11 = ay * r1 + by * r4 + cy * r7
    F12 = ay * r2 + by * r5 + cy * r8
    F20 = az * r0 + bz * r3 + cz * r6
    F21 = az * r1 + bz * r4 + cz * r7
    F22 = az * r2 + bz * r5 + cz * r8
    b00 = F00 * F00 + F01 * F01 + F02 * F02
    b11 = F10 * F10 + F11 * F11 + F12 * F12
    b22 = F20 * F20 + F21 * F21 + F22 * F22
    b01 = F00 * F10 + F01 * F11 + F02 * F12
    b12 = F10 * F20 + F11 * F21 + F12 * F22
    b20 = F20 * F00 + F21 * F01 + F22 * F02
    inv_j = 6.0 * V0 * inv
    cr = np.cbrt(inv_j)
    c = mu * cr * cr * inv_j  # Cauchy deviator = mu J^-5/3 dev(b)
    tr3 = (b00 + b11 + b22) * (1.0 / 3.0)
    if p_source == 0:
        p = K * math.log(J) * inv_j
    else:
        p = 0.25 * (pressure[n0] + pressure[n1] + pressure[n2] + pressure[n3])
    # volumetric increment tr(dt D) = dt div v with the current gradients
    trd = dt * (v[n0, 0] * g0x + v[n0, 1] * g0y + v[n0, 2] * g0z + v[n1, 0] * g1x + v[n1, 1] * g1y
                + v[n1, 2] * g1z + v[n2, 0] * g2x + v[n2, 1] * g2y + v[n2, 2] * g2z
                + v[n3, 0] * g3x + v[n3, 1] * g3y + v[n3, 2] * g3z)
    vol = vol6 * (1.0 / 6.0)
    sigma_bv, dt_e = _viscosity_and_dt_g(trd * inv_dt, elem_rho[e] * inv_j, K + 4.0 / 3.0 * mu, b1, b2,
                                         g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z)
    w_visc[e] += vol * sigma_bv * trd
    elem_dt[e] = dt_e
    ph = p + sigma_bv
    _store_forces(fe, e, vol, c * (b00 - tr3) + ph, c * (b11 - tr3) + ph, c * (b22 - tr3) + ph,
                  c * b01, c * b12, c * b20,
                  g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z)


@nb.njit(**HOT_LOOP)
def j2_forces(e0, e1, tets, x, v, dt, volume0, elem_mat, mat_K, mat_mu, hard_eps, hard_sig, hard_n,
              hard_final, elem_rho, b1, b2, p_source, pressure, statevars, fe, elem_dt, w_visc):
    """J2 elements e0 <= e < e1: stress update, forces into fe, stable increments into elem_dt."""
    inv_dt = 1.0 / dt if dt > 0.0 else 0.0
    for e in prange(e0, e1):
        _j2_element(e, e - e0, tets, x, v, dt, inv_dt, volume0, elem_mat, mat_K, mat_mu, hard_eps, hard_sig,
                    hard_n, hard_final, elem_rho, b1, b2, p_source, pressure, statevars, fe, elem_dt, w_visc)


@nb.njit(**HOT_LOOP)
def elastic_forces(e0, e1, tets, x, v, dt, volume0, dref_inv, elem_mat, mat_K, mat_mu, elem_rho, b1, b2,
                   p_source, pressure, fe, elem_dt, w_visc):
    """Elastic elements e0 <= e < e1: forces into fe, stable increments into elem_dt."""
    inv_dt = 1.0 / dt if dt > 0.0 else 0.0
    for e in prange(e0, e1):
        _elastic_element(e, tets, x, v, dt, inv_dt, volume0, dref_inv, elem_mat, mat_K, mat_mu, elem_rho, b1, b2,
                         p_source, pressure, fe, elem_dt, w_visc)


@nb.njit(**HOT_LOOP)
def element_volumes(e0, e1, tets, x, vol_out):
    """Current volumes v_e (mm^3) of elements e0 <= e < e1 (first pass of tet4-anp)."""
    for e in prange(e0, e1):
        vol_out[e] = _volume6(x, tets[e, 0], tets[e, 1], tets[e, 2], tets[e, 3]) * (1.0 / 6.0)


@nb.njit(**HOT_LOOP)
def nodal_pressures(a0, a1, ptr, elems, vol_cur, node_volume0, node_K, pressure):
    """Nodal Cauchy mean stress p_a = K ln J_a / J_a, J_a = sum_e v_e / V0_a (second pass of tet4-anp)."""
    for a in prange(a0, a1):
        s = 0.0
        for k in range(ptr[a], ptr[a + 1]):
            s += vol_cur[elems[k]]
        Ja = s / node_volume0[a]
        pressure[a] = node_K[a] * math.log(Ja) / Ja if Ja > 0.0 else math.nan


@nb.njit(**HOT_LOOP)
def gather_internal(ptr, elems, local, fe, v, dt, fint, force, w_int):
    """Node-parallel gather of element forces (deterministic, no atomics).

    fint_a = sum_e fe[e, local]; the internal work w_int_a += (fint_old + fint_new)/2 . dt v_a
    (trapezoidal rule over the last position increment); force_a = -fint_a, to which the
    contact and wall terms then add.
    """
    for a in prange(fint.shape[0]):
        fx = 0.0
        fy = 0.0
        fz = 0.0
        for k in range(ptr[a], ptr[a + 1]):
            e = elems[k]
            l = local[k]
            fx += fe[e, l, 0]
            fy += fe[e, l, 1]
            fz += fe[e, l, 2]
        w_int[a] += 0.5 * dt * ((fint[a, 0] + fx) * v[a, 0] + (fint[a, 1] + fy) * v[a, 1]
                                + (fint[a, 2] + fz) * v[a, 2])
        fint[a, 0] = fx
        fint[a, 1] = fy
        fint[a, 2] = fz
        force[a, 0] = -fx
        force[a, 1] = -fy
        force[a, 2] = -fz


@nb.njit(**HOT_LOOP)
def kick_drift(force, inv_mass, v, x, dt_kick, dt_drift):
    """Central difference: v += dt_kick f / m;  x += dt_drift v."""
    for a in prange(x.shape[0]):
        for i in range(3):
            v[a, i] += dt_kick * force[a, i] * inv_mass[a]
            x[a, i] += dt_drift * v[a, i]


@nb.njit(cache=True)
def min_increment(elem_dt):
    """(smallest element increment, its element, first bad element or -1). A bad element is one
    whose increment is negative (inverted) or not finite."""
    best = math.inf
    where = -1
    for e in range(elem_dt.shape[0]):
        d = elem_dt[e]
        if not (d > 0.0) or not math.isfinite(d):
            return d, e, e
        if d < best:
            best = d
            where = e
    return best, where, -1


@nb.njit(cache=True)
def on_step_kinetic_energy(mass, v, force, inv_mass, half_dt):
    """ALLKE = sum_a m_a |v_a + dt/2 f_a / m_a|^2 / 2 (mJ) with the on-step velocity; serial, so
    the sum has the same bits on any thread count (and no BLAS call: an np.dot here waits on
    BLAS threads for milliseconds on a busy machine)."""
    ke = 0.0
    for a in range(v.shape[0]):
        s = 0.0
        for i in range(3):
            w = v[a, i] + half_dt * force[a, i] * inv_mass[a]
            s += w * w
        ke += mass[a] * s
    return 0.5 * ke
