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
      f     = q_tr - J sigma_y(eps_p)  <= 0  elastic, else
      d_eps = root of  q_tr - 3 mu d_eps - J sigma_y(eps_p + d_eps) = 0   (exact for a
              piecewise-linear table: solved segment by segment)
      s     = s_tr (1 - 3 mu d_eps / q_tr)

  Yield convention: the hardening table sigma_y(eps_p) is the Cauchy (true) yield stress, as
  Abaqus and CalculiX read *PLASTIC; the Kirchhoff deviator s = J sigma_dev is compared with
  the Kirchhoff yield stress J sigma_y, J the current volume ratio, so the von Mises Cauchy
  stress q / J equals the table's value on the yield surface. The plastic dissipation per
  reference volume is the Kirchhoff yield stress times the plastic strain increment,
  J (sigma_y(eps_p) + sigma_y(eps_p + d_eps)) / 2 d_eps (trapezoidal).

  dD, dW are the symmetric and skew parts of the incremental displacement gradient taken with
  respect to the mid-step configuration, which makes a rigid rotation produce exactly dD = 0.
"""

from __future__ import annotations

import math

import numba as nb


SQRT_3_2 = math.sqrt(1.5)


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
def return_map(q_trial, eps_p, mu, J, table_eps, table_sig, table_slope, row, n_rows):
    """(d_eps, J sigma_y(eps_p)): the radial-return increment and the Kirchhoff yield stress at
    the start of the increment, in one walk of the table.

    Solves q_trial - 3 mu d - J sigma_y(eps_p + d) = 0 exactly for the piecewise-linear Cauchy
    table sigma_y: on segment j the hardening modulus h_j is constant and the residual is
    linear, d = (q_trial - J sig_j - J h_j (eps_p - eps_j)) / (3 mu + J h_j); the first segment
    whose interval contains eps_p + d holds the root because the residual decreases
    monotonically in d (3 mu + J h_j > 0: the parameter class refuses steeper softening for J
    up to 1, and compaction has J <= 1). 0 when q_trial <= J sigma_y(eps_p) (elastic).

    ``table_eps``/``table_sig`` are the 2-D (material, row) tables of the model and ``row`` the
    material, so the element loop creates no array views. ``table_slope[row, j]`` is h_j =
    (sig_j+1 - sig_j) / (eps_j+1 - eps_j) for j < n_rows - 1 and the slope past the last row at
    j = n_rows - 1, divided once when the model is built (``solver.model.hardening_slopes``: the
    same division, so the same bits as dividing here). The Kirchhoff yield stress at the end
    of the increment is q_trial - 3 mu d_eps (the return-map equation), so callers need no
    second table walk for the dissipation.
    """
    last = n_rows - 1
    if eps_p >= table_eps[row, last]:
        j = last
        sy = table_sig[row, last] + table_slope[row, last] * (eps_p - table_eps[row, last])
    else:
        j = 0
        while j < last - 1 and eps_p >= table_eps[row, j + 1]:
            j += 1
        sy = table_sig[row, j] + table_slope[row, j] * (eps_p - table_eps[row, j])
    tau_y = J * sy
    if q_trial <= tau_y:
        return 0.0, tau_y
    # first segment: J sigma_y(eps_p + d) = tau_y + J h d
    h = table_slope[row, j]
    d = (q_trial - tau_y) / (3.0 * mu + J * h)
    while j < last and eps_p + d > table_eps[row, j + 1]:
        j += 1
        h = table_slope[row, j]
        d = (q_trial - J * (table_sig[row, j] + h * (eps_p - table_eps[row, j]))) / (3.0 * mu + J * h)
    return d, tau_y


@nb.njit(cache=True, inline="always")
def j2_update(s0, s1, s2, s3, s4, s5, G00, G01, G02, G10, G11, G12, G20, G21, G22, eps_p, J, mu,
              table_eps, table_sig, table_slope, row, n_rows):
    """The J2 update of one material point (the only one in mpfem; the element kernels inline it).

    In: the deviatoric Kirchhoff stress s_n = (s0..s5, order xx, yy, zz, xy, yz, zx, MPa), the
    incremental displacement gradient G = d(du)/dx_mid with respect to the mid-step
    configuration (row-major G_ij = d du_i / d x_j), the equivalent plastic strain eps_p, the
    current volume ratio J and the shear modulus mu (MPa); the Cauchy hardening table of
    material ``row`` with its segment slopes (``return_map``). Out: (s0..s5 updated, new eps_p,
    plastic dissipation per reference volume in MPa = mJ/mm^3). Equations: module docstring (dD = sym G, dW = skew G, A = dW / 2).
    """
    s0, s1, s2, s3, s4, s5 = hughes_winget_rotated(
        s0, s1, s2, s3, s4, s5, 0.25 * (G21 - G12), 0.25 * (G02 - G20), 0.25 * (G10 - G01))
    tr3 = (G00 + G11 + G22) * (1.0 / 3.0)
    two_mu = 2.0 * mu
    s0 += two_mu * (G00 - tr3)
    s1 += two_mu * (G11 - tr3)
    s2 += two_mu * (G22 - tr3)
    s3 += mu * (G01 + G10)
    s4 += mu * (G12 + G21)
    s5 += mu * (G20 + G02)
    ss = s0 * s0 + s1 * s1 + s2 * s2 + 2.0 * (s3 * s3 + s4 * s4 + s5 * s5)
    q = SQRT_3_2 * math.sqrt(ss)
    d, tau_y0 = return_map(q, eps_p, mu, J, table_eps, table_sig, table_slope, row, n_rows)
    dissipation = 0.0
    if d > 0.0:
        three_mu_d = 3.0 * mu * d
        # six scalar components scaled in place (the element kernels do the same on theirs):
        # scalars, not a small array, keep the inlined update allocation-free
        scale = 1.0 - three_mu_d / q
        s0 *= scale
        s1 *= scale
        s2 *= scale
        s3 *= scale
        s4 *= scale
        s5 *= scale
        # J sigma_y(eps_p + d) = q - 3 mu d at the root of the return map
        dissipation = 0.5 * (tau_y0 + (q - three_mu_d)) * d
        eps_p += d
    return s0, s1, s2, s3, s4, s5, eps_p, dissipation
