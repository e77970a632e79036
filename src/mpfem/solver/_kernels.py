"""Hot kernels of the explicit step (numba). Arrays and floats only; no allocation inside.

Conventions
-----------
x, v        (n_nodes, 3) current positions (mm) and half-step velocities (mm/s)
tets        (n_tets, 4) int32 (``solver.model.INDEX``), positively oriented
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

rho is the current (mass-scaled) element density rho0 / J, c_d = sqrt(M / rho) with M the current
dilatational modulus (K / J^2 + 4 mu / (3 J), an upper bound of the tangent: ``_dilatational_modulus``).
"""

from __future__ import annotations

import math

import numba as nb
from numba import prange

import numpy as np

from mpfem.material._kernels import j2_update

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
def _prologue(e, tets, x, volume0):
    """Shared start of every element kernel: the node numbers, the edges a = x1 - x0,
    b = x2 - x0, c = x3 - x0, the current shape-function gradients g0..g3 (grad N_a, 1/mm),
    6v and J = v / V0. When J is not in (0, inf) the gradients are meaningless and the caller
    zeroes the element."""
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
    J = vol6 / (6.0 * volume0[e])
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
    return (n0, n1, n2, n3, ax, ay, az, bx, by, bz, cx, cy, cz,
            g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z, vol6, J)


@nb.njit(cache=True, inline="always")
def _dilatational_modulus(K, mu, inv_j):
    """Current Cauchy dilatational modulus (MPa) of the K ln J volumetric law and a Kirchhoff
    shear modulus mu, as an upper bound without a logarithm: the tangent bulk modulus
    d p / d ln J = K (1 - ln J) / J of p = K ln J / J is at most K / J^2 (ln J >= 1 - 1 / J;
    2 % above it at J = 0.8, 0.1 % at J = 0.95), so M = K / J^2 + 4 mu / (3 J). With the current
    density rho0 / J the wave speed is c_d = sqrt((K / J + 4 mu / 3) / rho0): for nu = 0.49,
    5 % (J = 0.95) and 25 % (J = 0.8) above the reference modulus with the current density,
    sqrt((K + 4 mu / 3) J / rho0), that the element bound used before."""
    return (K * inv_j + (4.0 / 3.0) * mu) * inv_j


@nb.njit(cache=True, inline="always")
def _mean_stress(p_source, K, J, inv_j, pressure, n0, n1, n2, n3):
    """Cauchy mean stress of the element (MPa): K ln J / J (p_source 0) or the mean of the
    four nodal pressures (p_source 1, tet4-anp, which needs no logarithm here)."""
    if p_source == 0:
        return K * math.log(J) * inv_j
    return 0.25 * (pressure[n0] + pressure[n1] + pressure[n2] + pressure[n3])


@nb.njit(cache=True, inline="always")
def _neo_hookean_deviator(e, dref_inv, mu, inv_j, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Cauchy deviator mu J^-5/3 dev(F F^T) (xx, yy, zz, xy, yz, zx; MPa), F = D D_ref^-1 with
    D the current edge matrix (columns a, b, c) and D_ref^-1 the row-major ``dref_inv[e]``."""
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
    cr = np.cbrt(inv_j)
    c = mu * cr * cr * inv_j  # Cauchy deviator = mu J^-5/3 dev(b)
    tr3 = (b00 + b11 + b22) * (1.0 / 3.0)
    return c * (b00 - tr3), c * (b11 - tr3), c * (b22 - tr3), c * b01, c * b12, c * b20


@nb.njit(cache=True, inline="always")
def _j2_element(e, k, tets, x, v, dt, inv_dt, volume0, elem_mat, mat_K, mat_mu, hard_eps, hard_sig, hard_slope,
                hard_n, elem_rho, b1, b2, p_source, pressure, statevars, fe, elem_dt, w_visc):
    """J2 update and internal forces of element e (state row k). ``p_source``: 0 element
    pressure, 1 the mean of the nodal pressures in ``pressure``.

    Every 3x3 quantity lives in scalars: the node data are loaded once, the state row is read
    once and written once. The incremental displacement gradient w.r.t. the mid-step
    configuration is G = dt sum_a v_a (x) grad_mid N_a = dt (dV) cof(D_mid)^T / det(D_mid), with
    dV the velocity differences v_i - v_0 along the edges and cof the cofactors (the same
    cross products as the current gradients, on x - dt/2 v). The stress update itself is
    ``material._kernels.j2_update``.
    """
    (n0, n1, n2, n3, ax, ay, az, bx, by, bz, cx, cy, cz,
     g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z, vol6, J) = _prologue(e, tets, x, volume0)
    if not (J > 0.0 and J < math.inf):
        _zero_element(fe, elem_dt, e)
        return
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
    V0 = volume0[e]
    s0, s1, s2, s3, s4, s5, eps_p, dissipation = j2_update(
        statevars[k, 0], statevars[k, 1], statevars[k, 2], statevars[k, 3], statevars[k, 4], statevars[k, 5],
        G00, G01, G02, G10, G11, G12, G20, G21, G22, statevars[k, 6], J, mu,
        hard_eps, hard_sig, hard_slope, m, hard_n[m])
    statevars[k, 0] = s0
    statevars[k, 1] = s1
    statevars[k, 2] = s2
    statevars[k, 3] = s3
    statevars[k, 4] = s4
    statevars[k, 5] = s5
    statevars[k, 6] = eps_p
    statevars[k, 7] += dissipation * V0
    trd = G00 + G11 + G22
    inv_j = 1.0 / J
    p = _mean_stress(p_source, K, J, inv_j, pressure, n0, n1, n2, n3)
    vol = vol6 * (1.0 / 6.0)
    sigma_bv, dt_e = _viscosity_and_dt_g(trd * inv_dt, elem_rho[e] * inv_j, _dilatational_modulus(K, mu, inv_j),
                                         b1, b2, g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z)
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
    (n0, n1, n2, n3, ax, ay, az, bx, by, bz, cx, cy, cz,
     g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z, vol6, J) = _prologue(e, tets, x, volume0)
    if not (J > 0.0 and J < math.inf):
        _zero_element(fe, elem_dt, e)
        return
    m = elem_mat[e]
    K = mat_K[m]
    mu = mat_mu[m]
    inv_j = 1.0 / J
    d0, d1, d2, d3, d4, d5 = _neo_hookean_deviator(e, dref_inv, mu, inv_j, ax, ay, az, bx, by, bz, cx, cy, cz)
    p = _mean_stress(p_source, K, J, inv_j, pressure, n0, n1, n2, n3)
    # volumetric increment tr(dt D) = dt div v with the current gradients
    trd = dt * (v[n0, 0] * g0x + v[n0, 1] * g0y + v[n0, 2] * g0z + v[n1, 0] * g1x + v[n1, 1] * g1y
                + v[n1, 2] * g1z + v[n2, 0] * g2x + v[n2, 1] * g2y + v[n2, 2] * g2z
                + v[n3, 0] * g3x + v[n3, 1] * g3y + v[n3, 2] * g3z)
    vol = vol6 * (1.0 / 6.0)
    sigma_bv, dt_e = _viscosity_and_dt_g(trd * inv_dt, elem_rho[e] * inv_j, _dilatational_modulus(K, mu, inv_j),
                                         b1, b2, g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z)
    w_visc[e] += vol * sigma_bv * trd
    elem_dt[e] = dt_e
    ph = p + sigma_bv
    _store_forces(fe, e, vol, d0 + ph, d1 + ph, d2 + ph, d3, d4, d5,
                  g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z)


@nb.njit(**HOT_LOOP)
def j2_forces(e0, e1, tets, x, v, dt, volume0, elem_mat, mat_K, mat_mu, hard_eps, hard_sig, hard_slope,
              hard_n, elem_rho, b1, b2, p_source, pressure, statevars, fe, elem_dt, w_visc, block, bound_low,
              bound_at):
    """J2 elements e0 <= e < e1: stress update, forces into fe, stable increments into elem_dt,
    and the element bound of each block of ``block`` elements (``_block_bound``)."""
    inv_dt = 1.0 / dt if dt > 0.0 else 0.0
    for b in prange(bound_low.shape[0]):
        lo = e0 + b * block
        hi = min(lo + block, e1)
        for e in range(lo, hi):
            _j2_element(e, e - e0, tets, x, v, dt, inv_dt, volume0, elem_mat, mat_K, mat_mu, hard_eps, hard_sig,
                        hard_slope, hard_n, elem_rho, b1, b2, p_source, pressure, statevars, fe, elem_dt, w_visc)
        _block_bound(elem_dt, lo, hi, b, bound_low, bound_at)


@nb.njit(**HOT_LOOP)
def elastic_forces(e0, e1, tets, x, v, dt, volume0, dref_inv, elem_mat, mat_K, mat_mu, elem_rho, b1, b2,
                   p_source, pressure, fe, elem_dt, w_visc, block, bound_low, bound_at):
    """Elastic elements e0 <= e < e1: forces into fe, stable increments into elem_dt, and the
    element bound of each block of ``block`` elements (``_block_bound``)."""
    inv_dt = 1.0 / dt if dt > 0.0 else 0.0
    for b in prange(bound_low.shape[0]):
        lo = e0 + b * block
        hi = min(lo + block, e1)
        for e in range(lo, hi):
            _elastic_element(e, tets, x, v, dt, inv_dt, volume0, dref_inv, elem_mat, mat_K, mat_mu, elem_rho,
                             b1, b2, p_source, pressure, fe, elem_dt, w_visc)
        _block_bound(elem_dt, lo, hi, b, bound_low, bound_at)


@nb.njit(cache=True, inline="always")
def _scan_increments(elem_dt, lo, hi):
    """(smallest increment, its element, first bad element or -1) of elements lo <= e < hi, in
    order: the first element of the smallest increment (strict <); a bad element (increment
    negative, zero, NaN or inf) ends the scan."""
    best = math.inf
    where = -1
    for e in range(lo, hi):
        d = elem_dt[e]
        if not (d > 0.0) or not math.isfinite(d):
            return d, e, e
        if d < best:
            best = d
            where = e
    return best, where, -1


@nb.njit(cache=True, inline="always")
def _block_bound(elem_dt, lo, hi, b, bound_low, bound_at):
    """Block b's element bound into bound_low[b] (s) and bound_at[b] = (its element, first bad
    element or -1): the scan of the block's increments just written, still in the cache."""
    low, where, bad = _scan_increments(elem_dt, lo, hi)
    bound_low[b] = math.inf if bad >= 0 else low
    bound_at[b, 0] = where
    bound_at[b, 1] = bad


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
def gather_internal(ptr, slots, fe, v, dt, fint, force, w_int):
    """Node-parallel gather of element forces (deterministic, no atomics).

    fint_a = sum_e fe[e, local] over the CSR slots of node a, in ascending element order (slot
    4 e + local, ``solver.model.Topology``: one int32 load per term, the row of fe viewed as
    (4 m, 3)); the internal work w_int_a += (fint_old + fint_new)/2 . dt v_a (trapezoidal rule
    over the last position increment); force_a = -fint_a, to which the contact and wall terms
    then add.
    """
    rows = fe.reshape((fe.shape[0] * 4, 3))
    for a in prange(fint.shape[0]):
        fx = 0.0
        fy = 0.0
        fz = 0.0
        for k in range(ptr[a], ptr[a + 1]):
            r = slots[k]
            fx += rows[r, 0]
            fy += rows[r, 1]
            fz += rows[r, 2]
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
    """(smallest element increment, its element, first bad element or -1), the serial scan of
    every element in order. A bad element is one whose increment is negative (inverted), zero or
    not finite."""
    return _scan_increments(elem_dt, 0, elem_dt.shape[0])


@nb.njit(cache=True)
def combined_bound(elem_dt, bound_low, bound_at):
    """``min_increment``'s three numbers from the blocks' bounds (``_block_bound``; blocks in
    element order): the first bad element is in the first block that has one, and the strict
    ``<`` keeps the first block of the smallest increment, whose element is the first of it
    there, so the result is the serial scan's on any thread count and block size."""
    best = math.inf
    where = -1
    for b in range(bound_low.shape[0]):
        bad = bound_at[b, 1]
        if bad >= 0:
            return elem_dt[bad], bad, bad
        if bound_low[b] < best:
            best = bound_low[b]
            where = bound_at[b, 0]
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


# -- element stresses for output and tests (the kernels' own stresses) ----------------------------


@nb.njit(**HOT_LOOP)
def elastic_stresses(e0, e1, tets, x, volume0, dref_inv, elem_mat, mat_K, mat_mu, p_source, pressure, out):
    """Cauchy stress (xx, yy, zz, xy, yz, zx; MPa) of elastic elements e0 <= e < e1 into out[e]:
    the neo-Hookean deviator and the mean stress of the force kernel (without bulk viscosity);
    NaN for an inverted element."""
    for e in prange(e0, e1):
        (n0, n1, n2, n3, ax, ay, az, bx, by, bz, cx, cy, cz,
         g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z, vol6, J) = _prologue(e, tets, x, volume0)
        if not (J > 0.0 and J < math.inf):
            for i in range(6):
                out[e, i] = math.nan
            continue
        m = elem_mat[e]
        inv_j = 1.0 / J
        d0, d1, d2, d3, d4, d5 = _neo_hookean_deviator(e, dref_inv, mat_mu[m], inv_j, ax, ay, az, bx, by, bz,
                                                       cx, cy, cz)
        p = _mean_stress(p_source, mat_K[m], J, inv_j, pressure, n0, n1, n2, n3)
        out[e, 0] = d0 + p
        out[e, 1] = d1 + p
        out[e, 2] = d2 + p
        out[e, 3] = d3
        out[e, 4] = d4
        out[e, 5] = d5


@nb.njit(**HOT_LOOP)
def j2_stresses(e0, e1, tets, x, volume0, elem_mat, mat_K, p_source, pressure, statevars, out):
    """Cauchy stress of J2 elements e0 <= e < e1 into out[e]: the stored Kirchhoff deviator of
    the last update divided by J, plus the force kernel's mean stress (no bulk viscosity)."""
    for e in prange(e0, e1):
        n0 = tets[e, 0]
        n1 = tets[e, 1]
        n2 = tets[e, 2]
        n3 = tets[e, 3]
        J = _volume6(x, n0, n1, n2, n3) / (6.0 * volume0[e])
        if not (J > 0.0 and J < math.inf):
            for i in range(6):
                out[e, i] = math.nan
            continue
        k = e - e0
        inv_j = 1.0 / J
        p = _mean_stress(p_source, mat_K[elem_mat[e]], J, inv_j, pressure, n0, n1, n2, n3)
        for i in range(6):
            out[e, i] = statevars[k, i] * inv_j
        for i in range(3):
            out[e, i] += p


# -- the global stable-increment estimator: a matrix-free stiffness product ------------------------


@nb.njit(**HOT_LOOP)
def tangent_product(e0, e1, tets, x, volume0, elem_mat, mat_K, mat_mu, p_source, u, dv, fe):
    """Element forces fe = v B^T C B u of the elastic tangent at the current geometry, for
    elements e0 <= e < e1 and nodal displacements u (n, 3) (1/mm -> N/mm when u is in mm).

    B u = sym(sum_a u_a (x) grad N_a) = eps, with the current gradients; C the isotropic
    Cauchy tangent of the current state: shear modulus mu / J and, for the plain tet
    (p_source 0), bulk modulus K_t = K (1 - ln J) / J (d p / d ln J of p = K ln J / J).
    Stress-dependent (geometric) stiffness is left out. For tet4-anp (p_source 1) only the
    deviatoric part is added here and dv[e] = v tr(eps) is stored for ``nodal_tangent_pressure``.
    The elastic tangent bounds the elasto-plastic one from above, so the highest frequency
    found with it bounds that of a yielding body.
    """
    for e in prange(e0, e1):
        (n0, n1, n2, n3, ax, ay, az, bx, by, bz, cx, cy, cz,
         g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z, vol6, J) = _prologue(e, tets, x, volume0)
        if not (J > 0.0 and J < math.inf):
            for a in range(4):
                for i in range(3):
                    fe[e, a, i] = 0.0
            dv[e] = 0.0
            continue
        # H = sum_a u_a (x) g_a, row-major H_ij = du_i / dx_j
        H00 = u[n0, 0] * g0x + u[n1, 0] * g1x + u[n2, 0] * g2x + u[n3, 0] * g3x
        H01 = u[n0, 0] * g0y + u[n1, 0] * g1y + u[n2, 0] * g2y + u[n3, 0] * g3y
        H02 = u[n0, 0] * g0z + u[n1, 0] * g1z + u[n2, 0] * g2z + u[n3, 0] * g3z
        H10 = u[n0, 1] * g0x + u[n1, 1] * g1x + u[n2, 1] * g2x + u[n3, 1] * g3x
        H11 = u[n0, 1] * g0y + u[n1, 1] * g1y + u[n2, 1] * g2y + u[n3, 1] * g3y
        H12 = u[n0, 1] * g0z + u[n1, 1] * g1z + u[n2, 1] * g2z + u[n3, 1] * g3z
        H20 = u[n0, 2] * g0x + u[n1, 2] * g1x + u[n2, 2] * g2x + u[n3, 2] * g3x
        H21 = u[n0, 2] * g0y + u[n1, 2] * g1y + u[n2, 2] * g2y + u[n3, 2] * g3y
        H22 = u[n0, 2] * g0z + u[n1, 2] * g1z + u[n2, 2] * g2z + u[n3, 2] * g3z
        m = elem_mat[e]
        inv_j = 1.0 / J
        mu_t = mat_mu[m] * inv_j
        tr = H00 + H11 + H22
        tr3 = tr * (1.0 / 3.0)
        vol = vol6 * (1.0 / 6.0)
        if p_source == 0:
            pt = mat_K[m] * (1.0 - math.log(J)) * inv_j * tr
        else:
            pt = 0.0
            dv[e] = vol * tr
        two_mu = 2.0 * mu_t
        _store_forces(fe, e, vol, two_mu * (H00 - tr3) + pt, two_mu * (H11 - tr3) + pt, two_mu * (H22 - tr3) + pt,
                      mu_t * (H01 + H10), mu_t * (H12 + H21), mu_t * (H20 + H02),
                      g0x, g0y, g0z, g1x, g1y, g1z, g2x, g2y, g2z, g3x, g3y, g3z)


@nb.njit(**HOT_LOOP)
def nodal_tangent_coefficients(a0, a1, ptr, elems, vol_cur, node_volume0, node_K, coef):
    """coef_a = K_t(J_a) / (4 sum_e v_e) (MPa/mm^3) of tet4-anp nodes a0 <= a < a1, with
    K_t(J) = K (1 - ln J) / J the tangent of the nodal pressure K ln J_a / J_a."""
    for a in prange(a0, a1):
        s = 0.0
        for k in range(ptr[a], ptr[a + 1]):
            s += vol_cur[elems[k]]
        Ja = s / node_volume0[a]
        coef[a] = node_K[a] * (1.0 - math.log(Ja)) / Ja / (4.0 * s) if Ja > 0.0 else 0.0


@nb.njit(**HOT_LOOP)
def nodal_tangent_pressure(a0, a1, ptr, elems, dv, coef, dp):
    """dp_a = coef_a sum_e dv_e = K_t(J_a) d(ln J_a) / 4: a quarter of the linearised nodal
    pressure of tet4-anp (``add_nodal_tangent`` sums the four nodes of an element: their mean)."""
    for a in prange(a0, a1):
        s = 0.0
        for k in range(ptr[a], ptr[a + 1]):
            s += dv[elems[k]]
        dp[a] = coef[a] * s


@nb.njit(**HOT_LOOP)
def add_nodal_tangent(e0, e1, tets, x, dp, fe):
    """fe[e, a] += v_e (sum_b dp_b) grad N_a: the volumetric tangent forces of tet4-anp, which
    make sum_a K_t(J_a) / (4 W_a) w_a w_a^T (w_a = sum_e v_e grad N^e, W_a = sum_e v_e) the
    linearised nodal-pressure stiffness (symmetric, positive semidefinite)."""
    # The edge and cross-product lines repeat _prologue's on purpose: this kernel needs v grad N
    # (the unscaled cross products / 6), not the gradients and J, and keeps the estimator's bits
    # independent of the force kernels' arithmetic.
    for e in prange(e0, e1):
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
        # v grad N_a = cross products / 6 (the 1/6v of the gradient cancels the volume)
        q = (dp[n0] + dp[n1] + dp[n2] + dp[n3]) * (1.0 / 6.0)
        g1x = (by * cz - bz * cy) * q
        g1y = (bz * cx - bx * cz) * q
        g1z = (bx * cy - by * cx) * q
        g2x = (cy * az - cz * ay) * q
        g2y = (cz * ax - cx * az) * q
        g2z = (cx * ay - cy * ax) * q
        g3x = (ay * bz - az * by) * q
        g3y = (az * bx - ax * bz) * q
        g3z = (ax * by - ay * bx) * q
        fe[e, 0, 0] -= g1x + g2x + g3x
        fe[e, 0, 1] -= g1y + g2y + g3y
        fe[e, 0, 2] -= g1z + g2z + g3z
        fe[e, 1, 0] += g1x
        fe[e, 1, 1] += g1y
        fe[e, 1, 2] += g1z
        fe[e, 2, 0] += g2x
        fe[e, 2, 1] += g2y
        fe[e, 2, 2] += g2z
        fe[e, 3, 0] += g3x
        fe[e, 3, 1] += g3y
        fe[e, 3, 2] += g3z


@nb.njit(**HOT_LOOP)
def gather_nodes(ptr, slots, fe, out):
    """out_a = sum_e fe[e, local] over the CSR slots of node a (``gather_internal``;
    node-parallel, deterministic)."""
    rows = fe.reshape((fe.shape[0] * 4, 3))
    for a in prange(out.shape[0]):
        fx = 0.0
        fy = 0.0
        fz = 0.0
        for k in range(ptr[a], ptr[a + 1]):
            r = slots[k]
            fx += rows[r, 0]
            fy += rows[r, 1]
            fz += rows[r, 2]
        out[a, 0] = fx
        out[a, 1] = fy
        out[a, 2] = fz


@nb.njit(cache=True)
def serial_dot(a, b):
    """sum_i a_i b_i of two (n, 3) arrays, serial (the same bits on any thread count)."""
    s = 0.0
    for i in range(a.shape[0]):
        for j in range(3):
            s += a[i, j] * b[i, j]
    return s


@nb.njit(cache=True)
def add_springs(k_row, nodes, k):
    """k_row[nodes[i]] += k[i] in index order (what np.add.at does, without its overhead)."""
    for i in range(nodes.shape[0]):
        k_row[nodes[i]] += k[i]


@nb.njit(cache=True)
def spring_increment(k_row, dt_node, mass, margin_nodes, dt_safety):
    """Smallest dt_a = 2 / sqrt((2 / dt_node_a)^2 + k_row_a / m_a) over the nodes with springs
    (k_row_a != 0), and inf if none; nodes with margin_nodes[a] == 0 (margin_nodes of size n,
    else empty: every node keeps the margin) have dt_a / dt_safety instead (the solver's
    ``penalty_increment``, same arithmetic per node, the minimum does not depend on the order)."""
    best = np.inf
    flags = margin_nodes.shape[0] > 0
    for a in range(k_row.shape[0]):
        if k_row[a] == 0.0:
            continue
        w = 2.0 / dt_node[a]
        d = 2.0 / math.sqrt(w * w + k_row[a] / mass[a])
        if flags and margin_nodes[a] == 0:
            d = d / dt_safety
        if d < best:
            best = d
    return best


@nb.njit(cache=True, inline="always")
def _edge(x, a, b):
    """The edge vector x_b - x_a (mm), component by component."""
    return x[b, 0] - x[a, 0], x[b, 1] - x[a, 1], x[b, 2] - x[a, 2]


@nb.njit(cache=True, inline="always")
def _triple_product(ax, ay, az, bx, by, bz, cx, cy, cz):
    """a . (b x c) (mm^3) in the operation order of ``np.einsum("ij,ij->i", a, np.cross(b, c))``
    as numpy runs it here: cross product components a1 b2 - a2 b1, a2 b0 - a0 b2, a0 b1 - a1 b0,
    then einsum's two-lane sum of a length-3 dot, (a_x c_0 + a_z c_2) + a_y c_1."""
    return (ax * (by * cz - bz * cy) + az * (bx * cy - by * cx)) + ay * (bz * cx - bx * cz)


@nb.njit(cache=True, inline="always")
def _length2(dx, dy, dz):
    """|d|^2 (mm^2) in einsum's two-lane order, (dx dx + dz dz) + dy dy."""
    return (dx * dx + dz * dz) + dy * dy


@nb.njit(cache=True, parallel=True)
def tet_volumes6(tets, x, out):
    """out[e] = 6 v_e = d1 . (d2 x d3), d_i = x_i - x_0, of every tet, in the operation order of
    ``np.einsum("ij,ij->i", d1, np.cross(d2, d3))`` as numpy runs it here (cross product
    components a1 b2 - a2 b1, a2 b0 - a0 b2, a0 b1 - a1 b0; einsum's two-lane sum of a length-3
    dot, (d1x c0 + d1z c2) + d1y c1), without fused multiply-adds: the history's solid volume
    (``compaction.programme.current_solid_volume``) keeps the bits of that numpy expression at a
    fraction of its memory traffic (tests/contact/test_wall_near_nodes.py: equal to 1 ulp-level
    round-off wherever numpy sums in another order)."""
    for e in prange(tets.shape[0]):
        n0, n1, n2, n3 = tets[e, 0], tets[e, 1], tets[e, 2], tets[e, 3]
        ax, ay, az = _edge(x, n0, n1)
        bx, by, bz = _edge(x, n0, n2)
        cx, cy, cz = _edge(x, n0, n3)
        out[e] = _triple_product(ax, ay, az, bx, by, bz, cx, cy, cz)


@nb.njit(cache=True, parallel=True)
def quality_parts(tets, x, c, scaled_volume, l_rms):
    """Per tet, the two arrays of the quality 6 sqrt(2) v / L_rms^3 (``simulation._min_quality``)
    with the bits of its numpy expression: scaled_volume[e] = c * (d1 . (d2 x d3) / 6) (c = 6
    sqrt(2); the triple product in ``tet_volumes6``'s order) and l_rms[e] = sqrt(sum_j |d_j|^2 /
    6) over the six edges d_j = x_b - x_a, (a, b) = (0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3),
    each |d|^2 in einsum's two-lane order (dx dx + dz dz) + dy dy, the six summed in order as
    numpy's mean does; no fused multiply-adds. The power L^3 stays with numpy (its SIMD power
    rounds differently from libm's)."""
    for e in prange(tets.shape[0]):
        n0, n1, n2, n3 = tets[e, 0], tets[e, 1], tets[e, 2], tets[e, 3]
        ax, ay, az = _edge(x, n0, n1)
        bx, by, bz = _edge(x, n0, n2)
        cx, cy, cz = _edge(x, n0, n3)
        dx, dy, dz = _edge(x, n1, n2)
        ex, ey, ez = _edge(x, n1, n3)
        fx, fy, fz = _edge(x, n2, n3)
        scaled_volume[e] = c * (_triple_product(ax, ay, az, bx, by, bz, cx, cy, cz) / 6.0)
        s = _length2(ax, ay, az)
        s = s + _length2(bx, by, bz)
        s = s + _length2(cx, cy, cz)
        s = s + _length2(dx, dy, dz)
        s = s + _length2(ex, ey, ez)
        s = s + _length2(fx, fy, fz)
        l_rms[e] = math.sqrt(s / 6.0)
