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

from mpfem.material._kernels import hughes_winget_rotate, radial_return_increment, yield_stress

SQRT_3_2 = math.sqrt(1.5)


@nb.njit(cache=True, inline="always")
def _gradients(x, n0, n1, n2, n3):
    """6v and the current shape-function gradients (12 scalars) of one tet."""
    ax = x[n1, 0] - x[n0, 0]
    ay = x[n1, 1] - x[n0, 1]
    az = x[n1, 2] - x[n0, 2]
    bx = x[n2, 0] - x[n0, 0]
    by = x[n2, 1] - x[n0, 1]
    bz = x[n2, 2] - x[n0, 2]
    cx = x[n3, 0] - x[n0, 0]
    cy = x[n3, 1] - x[n0, 1]
    cz = x[n3, 2] - x[n0, 2]
    # b x c, c x a, a x b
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
    inv = 1.0 / vol6 if vol6 != 0.0 else 0.0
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
    return vol6, g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z


@nb.njit(cache=True, inline="always")
def _gradients_midstep(x, v, half_dt, n0, n1, n2, n3):
    """Shape-function gradients at the mid-step configuration x - dt/2 v (9 scalars, N_1..N_3)."""
    ax = (x[n1, 0] - half_dt * v[n1, 0]) - (x[n0, 0] - half_dt * v[n0, 0])
    ay = (x[n1, 1] - half_dt * v[n1, 1]) - (x[n0, 1] - half_dt * v[n0, 1])
    az = (x[n1, 2] - half_dt * v[n1, 2]) - (x[n0, 2] - half_dt * v[n0, 2])
    bx = (x[n2, 0] - half_dt * v[n2, 0]) - (x[n0, 0] - half_dt * v[n0, 0])
    by = (x[n2, 1] - half_dt * v[n2, 1]) - (x[n0, 1] - half_dt * v[n0, 1])
    bz = (x[n2, 2] - half_dt * v[n2, 2]) - (x[n0, 2] - half_dt * v[n0, 2])
    cx = (x[n3, 0] - half_dt * v[n3, 0]) - (x[n0, 0] - half_dt * v[n0, 0])
    cy = (x[n3, 1] - half_dt * v[n3, 1]) - (x[n0, 1] - half_dt * v[n0, 1])
    cz = (x[n3, 2] - half_dt * v[n3, 2]) - (x[n0, 2] - half_dt * v[n0, 2])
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
    inv = 1.0 / vol6 if vol6 != 0.0 else 0.0
    return g1x * inv, g1y * inv, g1z * inv, g2x * inv, g2y * inv, g2z * inv, g3x * inv, g3y * inv, g3z * inv


@nb.njit(cache=True, inline="always")
def _viscosity_and_dt(vol_rate, rho, L, m_dil, b1, b2):
    """Bulk-viscosity mean stress (MPa) and the element's stable increment (s)."""
    cd = math.sqrt(m_dil / rho)
    comp = max(0.0, -vol_rate)
    sigma_bv = rho * L * vol_rate * (b1 * cd + b2 * b2 * L * comp)
    xi = b1 + b2 * b2 * L * comp / cd
    dt_e = L / cd * (math.sqrt(1.0 + xi * xi) - xi)
    return sigma_bv, dt_e


@nb.njit(cache=True, inline="always")
def _shortest_altitude(g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z):
    m = max(g0x * g0x + g0y * g0y + g0z * g0z, g1x * g1x + g1y * g1y + g1z * g1z,
            g2x * g2x + g2y * g2y + g2z * g2z, g3x * g3x + g3y * g3y + g3z * g3z)
    return 1.0 / math.sqrt(m)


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
def _j2_element(e, e0, tets, x, v, dt, volume0, elem_mat, mat_K, mat_mu, hard_eps, hard_sig, hard_n,
                hard_final, elem_rho, b1, b2, p_source, pressure, statevars, fe, elem_dt, w_visc):
    """J2 update and internal forces of element e. ``p_source``: 0 element pressure, 1 the mean
    of the nodal pressures in ``pressure``."""
    n0 = tets[e, 0]
    n1 = tets[e, 1]
    n2 = tets[e, 2]
    n3 = tets[e, 3]
    vol6, g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z = _gradients(x, n0, n1, n2, n3)
    J = vol6 / (6.0 * volume0[e])
    if not (J > 0.0 and math.isfinite(J)):
        _zero_element(fe, elem_dt, e)
        return
    m = elem_mat[e]
    K = mat_K[m]
    mu = mat_mu[m]
    # incremental displacement gradient w.r.t. the mid-step configuration: G = sum_a dt v_a (x) grad_mid N_a
    h1x, h1y, h1z, h2x, h2y, h2z, h3x, h3y, h3z = _gradients_midstep(x, v, 0.5 * dt, n0, n1, n2, n3)
    u1x = dt * (v[n1, 0] - v[n0, 0])
    u1y = dt * (v[n1, 1] - v[n0, 1])
    u1z = dt * (v[n1, 2] - v[n0, 2])
    u2x = dt * (v[n2, 0] - v[n0, 0])
    u2y = dt * (v[n2, 1] - v[n0, 1])
    u2z = dt * (v[n2, 2] - v[n0, 2])
    u3x = dt * (v[n3, 0] - v[n0, 0])
    u3y = dt * (v[n3, 1] - v[n0, 1])
    u3z = dt * (v[n3, 2] - v[n0, 2])
    G00 = u1x * h1x + u2x * h2x + u3x * h3x
    G01 = u1x * h1y + u2x * h2y + u3x * h3y
    G02 = u1x * h1z + u2x * h2z + u3x * h3z
    G10 = u1y * h1x + u2y * h2x + u3y * h3x
    G11 = u1y * h1y + u2y * h2y + u3y * h3y
    G12 = u1y * h1z + u2y * h2z + u3y * h3z
    G20 = u1z * h1x + u2z * h2x + u3z * h3x
    G21 = u1z * h1y + u2z * h2y + u3z * h3y
    G22 = u1z * h1z + u2z * h2z + u3z * h3z
    k = e - e0
    s = statevars[k]
    hughes_winget_rotate(s, 0.25 * (G21 - G12), 0.25 * (G02 - G20), 0.25 * (G10 - G01))
    trd = G00 + G11 + G22
    tr3 = trd / 3.0
    two_mu = 2.0 * mu
    s[0] += two_mu * (G00 - tr3)
    s[1] += two_mu * (G11 - tr3)
    s[2] += two_mu * (G22 - tr3)
    s[3] += mu * (G01 + G10)
    s[4] += mu * (G12 + G21)
    s[5] += mu * (G20 + G02)
    ss = s[0] * s[0] + s[1] * s[1] + s[2] * s[2] + 2.0 * (s[3] * s[3] + s[4] * s[4] + s[5] * s[5])
    q = SQRT_3_2 * math.sqrt(ss)
    eps_p = statevars[k, 6]
    ne = hard_n[m]
    d = radial_return_increment(q, eps_p, mu, hard_eps[m], hard_sig[m], ne, hard_final[m])
    if d > 0.0:
        scale = 1.0 - 3.0 * mu * d / q
        for i in range(6):
            s[i] *= scale
        sy0 = yield_stress(eps_p, hard_eps[m], hard_sig[m], ne, hard_final[m])
        sy1 = yield_stress(eps_p + d, hard_eps[m], hard_sig[m], ne, hard_final[m])
        statevars[k, 6] = eps_p + d
        statevars[k, 7] += 0.5 * (sy0 + sy1) * d * volume0[e]
    if p_source == 0:
        p = K * math.log(J) / J
    else:
        p = 0.25 * (pressure[n0] + pressure[n1] + pressure[n2] + pressure[n3])
    L = _shortest_altitude(g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z)
    rho = elem_rho[e] / J
    vol_rate = trd / dt if dt > 0.0 else 0.0
    sigma_bv, dt_e = _viscosity_and_dt(vol_rate, rho, L, K + 4.0 / 3.0 * mu, b1, b2)
    vol = vol6 / 6.0
    w_visc[e] += vol * sigma_bv * trd
    elem_dt[e] = dt_e
    inv_j = 1.0 / J
    ph = p + sigma_bv
    _store_forces(fe, e, vol, s[0] * inv_j + ph, s[1] * inv_j + ph, s[2] * inv_j + ph,
                  s[3] * inv_j, s[4] * inv_j, s[5] * inv_j,
                  g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z)


@nb.njit(cache=True, inline="always")
def _elastic_element(e, tets, x, v, dt, volume0, dref_inv, elem_mat, mat_K, mat_mu, elem_rho, b1, b2,
                     p_source, pressure, fe, elem_dt, w_visc):
    """Neo-Hookean deviator (F = D D_ref^-1, tau_dev = mu dev(J^-2/3 F F^T)) and internal forces."""
    n0 = tets[e, 0]
    n1 = tets[e, 1]
    n2 = tets[e, 2]
    n3 = tets[e, 3]
    vol6, g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z = _gradients(x, n0, n1, n2, n3)
    J = vol6 / (6.0 * volume0[e])
    if not (J > 0.0 and math.isfinite(J)):
        _zero_element(fe, elem_dt, e)
        return
    m = elem_mat[e]
    K = mat_K[m]
    mu = mat_mu[m]
    r = dref_inv[e]
    # columns of D are the edges d_i = x_i - x_0; F = D R with R = D_ref^-1 (row-major 3x3)
    ax = x[n1, 0] - x[n0, 0]
    ay = x[n1, 1] - x[n0, 1]
    az = x[n1, 2] - x[n0, 2]
    bx = x[n2, 0] - x[n0, 0]
    by = x[n2, 1] - x[n0, 1]
    bz = x[n2, 2] - x[n0, 2]
    cx = x[n3, 0] - x[n0, 0]
    cy = x[n3, 1] - x[n0, 1]
    cz = x[n3, 2] - x[n0, 2]
    F00 = ax * r[0] + bx * r[3] + cx * r[6]
    F01 = ax * r[1] + bx * r[4] + cx * r[7]
    F02 = ax * r[2] + bx * r[5] + cx * r[8]
    F10 = ay * r[0] + by * r[3] + cy * r[6]
    F11 = ay * r[1] + by * r[4] + cy * r[7]
    F12 = ay * r[2] + by * r[5] + cy * r[8]
    F20 = az * r[0] + bz * r[3] + cz * r[6]
    F21 = az * r[1] + bz * r[4] + cz * r[7]
    F22 = az * r[2] + bz * r[5] + cz * r[8]
    b00 = F00 * F00 + F01 * F01 + F02 * F02
    b11 = F10 * F10 + F11 * F11 + F12 * F12
    b22 = F20 * F20 + F21 * F21 + F22 * F22
    b01 = F00 * F10 + F01 * F11 + F02 * F12
    b12 = F10 * F20 + F11 * F21 + F12 * F22
    b20 = F20 * F00 + F21 * F01 + F22 * F02
    c = mu * J ** (-2.0 / 3.0) / J  # Cauchy deviator = mu J^-5/3 dev(b)
    tr3 = (b00 + b11 + b22) / 3.0
    if p_source == 0:
        p = K * math.log(J) / J
    else:
        p = 0.25 * (pressure[n0] + pressure[n1] + pressure[n2] + pressure[n3])
    # volumetric rate tr(D) = div v with the current gradients
    trd = dt * (v[n0, 0] * g0x + v[n0, 1] * g0y + v[n0, 2] * g0z + v[n1, 0] * g1x + v[n1, 1] * g1y
                + v[n1, 2] * g1z + v[n2, 0] * g2x + v[n2, 1] * g2y + v[n2, 2] * g2z
                + v[n3, 0] * g3x + v[n3, 1] * g3y + v[n3, 2] * g3z)
    L = _shortest_altitude(g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z)
    rho = elem_rho[e] / J
    vol_rate = trd / dt if dt > 0.0 else 0.0
    sigma_bv, dt_e = _viscosity_and_dt(vol_rate, rho, L, K + 4.0 / 3.0 * mu, b1, b2)
    vol = vol6 / 6.0
    w_visc[e] += vol * sigma_bv * trd
    elem_dt[e] = dt_e
    ph = p + sigma_bv
    _store_forces(fe, e, vol, c * (b00 - tr3) + ph, c * (b11 - tr3) + ph, c * (b22 - tr3) + ph,
                  c * b01, c * b12, c * b20,
                  g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z)


@nb.njit(cache=True, parallel=True)
def j2_forces(e0, e1, tets, x, v, dt, volume0, elem_mat, mat_K, mat_mu, hard_eps, hard_sig, hard_n,
              hard_final, elem_rho, b1, b2, p_source, pressure, statevars, fe, elem_dt, w_visc):
    """J2 elements e0 <= e < e1: stress update, forces into fe, stable increments into elem_dt."""
    for e in prange(e0, e1):
        _j2_element(e, e0, tets, x, v, dt, volume0, elem_mat, mat_K, mat_mu, hard_eps, hard_sig, hard_n,
                    hard_final, elem_rho, b1, b2, p_source, pressure, statevars, fe, elem_dt, w_visc)


@nb.njit(cache=True, parallel=True)
def elastic_forces(e0, e1, tets, x, v, dt, volume0, dref_inv, elem_mat, mat_K, mat_mu, elem_rho, b1, b2,
                   p_source, pressure, fe, elem_dt, w_visc):
    """Elastic elements e0 <= e < e1: forces into fe, stable increments into elem_dt."""
    for e in prange(e0, e1):
        _elastic_element(e, tets, x, v, dt, volume0, dref_inv, elem_mat, mat_K, mat_mu, elem_rho, b1, b2,
                         p_source, pressure, fe, elem_dt, w_visc)


@nb.njit(cache=True, parallel=True)
def element_volumes(e0, e1, tets, x, vol_out):
    """Current volumes v_e (mm^3) of elements e0 <= e < e1 (first pass of tet4-anp)."""
    for e in prange(e0, e1):
        r = _gradients(x, tets[e, 0], tets[e, 1], tets[e, 2], tets[e, 3])
        vol_out[e] = r[0] / 6.0


@nb.njit(cache=True, parallel=True)
def nodal_pressures(a0, a1, ptr, elems, vol_cur, node_volume0, node_K, pressure):
    """Nodal Cauchy mean stress p_a = K ln J_a / J_a, J_a = sum_e v_e / V0_a (second pass of tet4-anp)."""
    for a in prange(a0, a1):
        s = 0.0
        for k in range(ptr[a], ptr[a + 1]):
            s += vol_cur[elems[k]]
        Ja = s / node_volume0[a]
        pressure[a] = node_K[a] * math.log(Ja) / Ja if Ja > 0.0 else math.nan


@nb.njit(cache=True, parallel=True)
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


@nb.njit(cache=True, parallel=True)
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
