"""Verification of the instrumented-die reduction (thesis ch. 4) and DPC parameters (§2.3.2.3)."""

import numpy as np
import pytest
from scipy.integrate import quad

from mpfem.errors import InputError
from mpfem.fit import (analyse_die, diametrical_strength, dpc_cap, dpc_hardening, dpc_shear_line, janssen_walker_mean,
                       uniaxial_strength, volumetric_plastic_strain)

D, H0 = 10.5, 13.5                # mm: instrumented die diameter and fill height (thesis §4.1.2)
AREA = np.pi * D**2 / 4
MASS = 0.6e-6                     # t (0.6 g)
ROUNDOFF = 1e-12


def janssen_die(mu, K, sigma_top, height):
    """Punch forces and mean wall stress of a Janssen compact σz(z) = σT exp(-4 μ K z / D)."""
    sigma_bottom = sigma_top * np.exp(-4 * mu * K * height / D)
    mean_axial = np.array([quad(lambda z: s * np.exp(-4 * mu * K * z / D), 0, h)[0] / h
                           for s, h in zip(sigma_top, height)])
    return sigma_top * AREA, sigma_bottom * AREA, K * mean_axial, mean_axial


def test_janssen_walker_average_is_the_height_mean_of_a_janssen_stress_field():
    height = np.array([12.0, 9.0, 7.0])
    FT, FB, _, mean_axial = janssen_die(0.25, 0.45, np.array([20.0, 80.0, 150.0]), height)
    np.testing.assert_allclose(janssen_walker_mean(FT / AREA, FB / AREA), mean_axial, rtol=1e-10)
    assert janssen_walker_mean(50.0, 50.0) == pytest.approx(50.0, rel=ROUNDOFF)    # no friction


def test_die_reduction_recovers_wall_friction_stress_ratio_density_and_strain():
    mu, K = 0.25, 0.45
    disp = np.array([1.5, 4.5, 6.5])
    height = H0 - disp
    FT, FB, sigma_r, mean_axial = janssen_die(mu, K, np.array([20.0, 80.0, 150.0]), height)
    out = analyse_die(disp, FT, FB, np.column_stack([sigma_r, sigma_r]), D, H0, MASS, solid_density=1.48e-9)
    np.testing.assert_allclose(out["friction"], mu, rtol=1e-9)
    np.testing.assert_allclose(out["stress_ratio"], K, rtol=1e-9)
    np.testing.assert_allclose(out["density"], MASS / (AREA * height), rtol=ROUNDOFF)
    np.testing.assert_allclose(out["axial_strain"], np.log(H0 / height), rtol=ROUNDOFF)
    np.testing.assert_allclose(out["p"], (mean_axial + 2 * sigma_r) / 3, rtol=1e-10)
    np.testing.assert_allclose(out["relative_density"], out["density"] / 1.48e-9, rtol=ROUNDOFF)


def test_frame_compliance_is_subtracted_before_the_density():
    # Measured punch travel = compact shortening + machine deflection k F: with the compliance
    # curve given, the density is that of the true height.
    from mpfem.fit import ComplianceCurve

    machine = ComplianceCurve(k=1e-5, d_s=0.0, F_s=1.0, r2=1.0)      # mm/N, a stiff frame
    disp, FT = np.array([2.0, 5.0]), np.array([5e3, 4e4])            # mm, N
    out = analyse_die(disp + machine.k * FT, FT, 0.8 * FT, 0.4 * FT / AREA, D, H0, MASS, compliance=machine)
    np.testing.assert_allclose(out["height"], H0 - disp, rtol=ROUNDOFF)


def test_swapped_punch_forces_are_an_input_error():
    with pytest.raises(InputError, match="swapped"):
        analyse_die([1.0], [10.0], [20.0], [1.0], D, H0, MASS)


def test_dpc_shear_line_passes_through_both_strength_tests():
    # Uniaxial compression: (p, q) = (σc/3, σc). Centre of a diametrical disc (plane stress,
    # σ1 = -σd tension, σ2 = 3σd): p = 2σd/3, q = √13 σd. Eq. 2-20 must put both on q = p tanβ + d.
    sc = float(uniaxial_strength(2500.0, 10.0))        # N, mm -> MPa
    sd = float(diametrical_strength(400.0, 10.0, 3.0))
    d, tb = dpc_shear_line(sc, sd)
    assert sc - (sc / 3) * tb - d == pytest.approx(0.0, abs=1e-12 * sc)
    assert np.sqrt(13) * sd - (2 * sd / 3) * tb - d == pytest.approx(0.0, abs=1e-12 * sc)


def cap_point_closed_die(R, pa, d, tb, alpha=0.0):
    """A point on the cap where the normal has dε_q/dε_v = 2/3 (closed die)."""
    xi = 1 + alpha - alpha * np.sqrt(1 + tb**2)
    X = R * (d + pa * tb)                       # horizontal semi-axis; vertical X ξ / R
    # normal ∝ ((p - pa)/X², q R²/(ξ² X²)); on the cap p - pa = X cos t, q = (X ξ/R) sin t
    t = np.arctan(2 / 3 * xi / R)               # from (R/ξ) tan t = 2/3
    return pa + X * np.cos(t), X * xi / R * np.sin(t)


@pytest.mark.parametrize("alpha", [0.0, 0.03])
def test_dpc_cap_from_closed_die_points_recovers_eccentricity_and_pb(alpha):
    d, tb = 3.0, 1.2
    R_true = np.array([0.6, 0.8, 1.1])
    pa_true = np.array([5.0, 20.0, 60.0])
    p, q = cap_point_closed_die(R_true, pa_true, d, tb, alpha)
    cap = dpc_cap(p, q, d, tb, alpha=alpha)
    np.testing.assert_allclose(cap["R"], R_true, rtol=1e-10)
    np.testing.assert_allclose(cap["p_b"], pa_true + R_true * (d + pa_true * tb), rtol=1e-10)
    fixed = dpc_cap(p, q, d, tb, eccentricity=R_true, alpha=alpha)
    np.testing.assert_allclose(fixed["p_a"], pa_true, rtol=1e-10)


def test_dpc_hardening_from_a_reduced_die_test_returns_pb_against_log_density():
    # Frictionless die whose (p, q) points are closed-die cap points of a known cap.
    d, tb, R_true = 3.0, 1.2, 0.8
    pa = np.array([10.0, 30.0, 60.0])
    p, q = cap_point_closed_die(R_true, pa, d, tb)
    sigma_r = p - q / 3                          # axial a = p + 2q/3, radial r = p - q/3
    sigma_a = p + 2 * q / 3
    disp = np.array([2.0, 4.0, 6.0])
    die = analyse_die(disp, sigma_a * AREA, sigma_a * AREA, sigma_r, D, H0, MASS, solid_density=1.48e-9)
    rho_in = MASS / (AREA * H0) / 1.48e-9
    out = dpc_hardening(die, d, tb, rho_in)
    np.testing.assert_allclose(out["R"], R_true, rtol=1e-10)
    np.testing.assert_allclose(out["p_b"], pa + R_true * (d + pa * tb), rtol=1e-10)
    np.testing.assert_allclose(out["eps_v_p"], np.log(H0 / (H0 - disp)), rtol=1e-12)


def test_volumetric_plastic_strain_is_log_density_ratio():
    assert volumetric_plastic_strain(0.9, 0.45) == pytest.approx(np.log(2.0), rel=ROUNDOFF)
