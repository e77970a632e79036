"""Pointwise material kernels (numba). They see only floats and arrays, never Python objects.

Stress storage: symmetric tensors as 6 scalars in the order (xx, yy, zz, xy, yz, zx).
Units: MPa for stresses and moduli, dimensionless strains.

Volumetric response, shared by every material (Hencky / logarithmic volumetric law)::

    tau_vol = K ln J            (Kirchhoff pressure, positive in tension)
    p_cauchy(J) = K ln J / J    (Cauchy mean stress)
    W_vol(J) = K/2 (ln J)^2     (stored energy per reference volume)

Deviatoric responses:

* ``elastic`` — decoupled compressible neo-Hookean::

      tau_dev = mu dev(b_bar),   b_bar = J^(-2/3) F F^T

  hyperelastic, hence exactly objective and energy conserving.

* ``j2`` — hypoelastic-plastic update of the deviatoric Kirchhoff stress s with the
  Hughes–Winget (1980) incrementally objective rotation and a radial return::

      Q     = (I - dW/2)^-1 (I + dW/2) = I + 2/(1 + |w|^2) (A + A^2),  A = dW/2, w = axial(A)
      s_tr  = Q s_n Q^T + 2 mu dev(dD)
      q_tr  = sqrt(3/2 s_tr:s_tr)
      f     = q_tr - sigma_y(eps_p)  <= 0  elastic, else
      d_eps = root of  q_tr - 3 mu d_eps - sigma_y(eps_p + d_eps) = 0   (exact for a
              piecewise-linear table: solved segment by segment)
      s     = s_tr (1 - 3 mu d_eps / q_tr)

  dD, dW are the symmetric and skew parts of the incremental displacement gradient taken with
  respect to the mid-step configuration, which makes a rigid rotation produce exactly dD = 0.
"""

from __future__ import annotations

import math

import numba as nb


SQRT_3_2 = math.sqrt(1.5)


@nb.njit(cache=True, inline="always")
def yield_stress(eps_p, table_eps, table_sig, n_rows, final_slope):
    """Piecewise-linear yield stress sigma_y(eps_p) (MPa) from a table; past the last row the
    stress grows with ``final_slope`` (0: perfectly plastic beyond the table)."""
    if eps_p >= table_eps[n_rows - 1]:
        return table_sig[n_rows - 1] + final_slope * (eps_p - table_eps[n_rows - 1])
    j = 0
    while j < n_rows - 2 and eps_p >= table_eps[j + 1]:
        j += 1
    h = (table_sig[j + 1] - table_sig[j]) / (table_eps[j + 1] - table_eps[j])
    return table_sig[j] + h * (eps_p - table_eps[j])


@nb.njit(cache=True, inline="always")
def radial_return_increment(q_trial, eps_p, mu, table_eps, table_sig, n_rows, final_slope):
    """Equivalent plastic strain increment of the J2 radial return (0 when elastic).

    Solves q_trial - 3 mu d - sigma_y(eps_p + d) = 0 exactly for a piecewise-linear
    sigma_y: on segment j the hardening modulus H_j is constant and the residual is linear; the first segment
    whose interval contains eps_p + d holds the root because the residual decreases
    monotonically in d (3 mu + H_j > 0 is checked by the parameter class).
    On segment j: d = (q_trial - sig_j - H_j (eps_p - eps_j)) / (3 mu + H_j).
    """
    sy = yield_stress(eps_p, table_eps, table_sig, n_rows, final_slope)
    if q_trial <= sy:
        return 0.0
    j = 0
    while j < n_rows - 1 and eps_p >= table_eps[j + 1]:
        j += 1
    while True:
        if j >= n_rows - 1:
            h = final_slope
            sig_j = table_sig[n_rows - 1]
            eps_j = table_eps[n_rows - 1]
        else:
            h = (table_sig[j + 1] - table_sig[j]) / (table_eps[j + 1] - table_eps[j])
            sig_j = table_sig[j]
            eps_j = table_eps[j]
        # sigma_y(eps) = sig_j + h (eps - eps_j) on this segment
        d = (q_trial - sig_j - h * (eps_p - eps_j)) / (3.0 * mu + h)
        if j >= n_rows - 1 or eps_p + d <= table_eps[j + 1]:
            return d
        j += 1


@nb.njit(cache=True, inline="always")
def hughes_winget_rotated(s00, s11, s22, s01, s12, s20, wx, wy, wz):
    """Q S Q^T for the symmetric S = (s00, s11, s22, s01, s12, s20), Q = I + c (A + A^2) the
    Cayley transform of the half spin increment A = skew with axial vector (wx, wy, wz),
    c = 2 / (1 + |w|^2). Scalars in, six scalars out (no array traffic in the element loop)."""
    # A = [[0, -wz, wy], [wz, 0, -wx], [-wy, wx, 0]]; A^2 = w w^T - |w|^2 I
    w2 = wx * wx + wy * wy + wz * wz
    c = 2.0 / (1.0 + w2)
    q00 = 1.0 + c * (wx * wx - w2)
    q11 = 1.0 + c * (wy * wy - w2)
    q22 = 1.0 + c * (wz * wz - w2)
    q01 = c * (-wz + wx * wy)
    q02 = c * (wy + wx * wz)
    q10 = c * (wz + wx * wy)
    q12 = c * (-wx + wy * wz)
    q20 = c * (-wy + wx * wz)
    q21 = c * (wx + wy * wz)
    # T = Q S
    t00 = q00 * s00 + q01 * s01 + q02 * s20
    t01 = q00 * s01 + q01 * s11 + q02 * s12
    t02 = q00 * s20 + q01 * s12 + q02 * s22
    t10 = q10 * s00 + q11 * s01 + q12 * s20
    t11 = q10 * s01 + q11 * s11 + q12 * s12
    t12 = q10 * s20 + q11 * s12 + q12 * s22
    t20 = q20 * s00 + q21 * s01 + q22 * s20
    t21 = q20 * s01 + q21 * s11 + q22 * s12
    t22 = q20 * s20 + q21 * s12 + q22 * s22
    # S' = T Q^T
    return (t00 * q00 + t01 * q01 + t02 * q02,
            t10 * q10 + t11 * q11 + t12 * q12,
            t20 * q20 + t21 * q21 + t22 * q22,
            t00 * q10 + t01 * q11 + t02 * q12,
            t10 * q20 + t11 * q21 + t12 * q22,
            t20 * q00 + t21 * q01 + t22 * q02)


@nb.njit(cache=True, inline="always")
def hughes_winget_rotate(s, wx, wy, wz):
    """Rotate the symmetric tensor s (6,) in place by Q = I + c (A + A^2), the Cayley transform
    of the half spin increment A = skew with axial vector (wx, wy, wz)."""
    s[0], s[1], s[2], s[3], s[4], s[5] = hughes_winget_rotated(s[0], s[1], s[2], s[3], s[4], s[5], wx, wy, wz)


@nb.njit(cache=True, inline="always")
def return_map(q_trial, eps_p, mu, table_eps, table_sig, row, n_rows, final_slope):
    """(d_eps, sigma_y(eps_p)): the radial-return increment of ``radial_return_increment`` and
    the yield stress at the start of the increment, in one walk of the table.

    ``table_eps``/``table_sig`` are the 2-D (material, row) tables of the model and ``row`` the
    material, so the element loop creates no array views. The yield stress at the end of the
    increment is q_trial - 3 mu d_eps (the return-map equation), so callers need no second
    table walk for the dissipation.
    """
    last = n_rows - 1
    if eps_p >= table_eps[row, last]:
        j = last
        h = final_slope
        sy = table_sig[row, last] + final_slope * (eps_p - table_eps[row, last])
    else:
        j = 0
        while j < last - 1 and eps_p >= table_eps[row, j + 1]:
            j += 1
        h = (table_sig[row, j + 1] - table_sig[row, j]) / (table_eps[row, j + 1] - table_eps[row, j])
        sy = table_sig[row, j] + h * (eps_p - table_eps[row, j])
    if q_trial <= sy:
        return 0.0, sy
    # first segment: sigma_y(eps_p + d) = sy + h d
    d = (q_trial - sy) / (3.0 * mu + h)
    while j < last and eps_p + d > table_eps[row, j + 1]:
        j += 1
        if j >= last:
            h = final_slope
            sig_j = table_sig[row, last]
            eps_j = table_eps[row, last]
        else:
            h = (table_sig[row, j + 1] - table_sig[row, j]) / (table_eps[row, j + 1] - table_eps[row, j])
            sig_j = table_sig[row, j]
            eps_j = table_eps[row, j]
        d = (q_trial - sig_j - h * (eps_p - eps_j)) / (3.0 * mu + h)
    return d, sy


@nb.njit(cache=True)
def j2_update_point(s, eps_p, dD, dW_axial, mu, table_eps, table_sig, n_rows, final_slope):
    """One J2 stress update at a material point (used by tests and by single-point drivers).

    s (6,) deviatoric Kirchhoff stress, updated in place; dD (6,) strain increment (engineering
    shear NOT used: dD[3:] are tensor components); dW_axial (3,) axial vector of dW/2.
    Returns (new eps_p, plastic dissipation per reference volume, MPa = mJ/mm^3).
    """
    hughes_winget_rotate(s, dW_axial[0], dW_axial[1], dW_axial[2])
    tr3 = (dD[0] + dD[1] + dD[2]) / 3.0
    s[0] += 2.0 * mu * (dD[0] - tr3)
    s[1] += 2.0 * mu * (dD[1] - tr3)
    s[2] += 2.0 * mu * (dD[2] - tr3)
    s[3] += 2.0 * mu * dD[3]
    s[4] += 2.0 * mu * dD[4]
    s[5] += 2.0 * mu * dD[5]
    ss = s[0] * s[0] + s[1] * s[1] + s[2] * s[2] + 2.0 * (s[3] * s[3] + s[4] * s[4] + s[5] * s[5])
    q = SQRT_3_2 * math.sqrt(ss)
    d = radial_return_increment(q, eps_p, mu, table_eps, table_sig, n_rows, final_slope)
    if d > 0.0:
        scale = 1.0 - 3.0 * mu * d / q
        for i in range(6):
            s[i] *= scale
        sy0 = yield_stress(eps_p, table_eps, table_sig, n_rows, final_slope)
        sy1 = yield_stress(eps_p + d, table_eps, table_sig, n_rows, final_slope)
        return eps_p + d, 0.5 * (sy0 + sy1) * d
    return eps_p, 0.0
