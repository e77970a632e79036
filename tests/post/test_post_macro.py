"""Verification of the macroscopic measures of a box cell (mpfem.post.macro).

Paths are built backwards from a prescribed Kirchhoff-stress/Hencky-strain law: lengths
L_i = L_i0 exp(-E_i) and wall forces F_i = (T_i / J) A_i, so every measure has a closed form.
"""

import numpy as np
import pytest

from mpfem.errors import InputError
from mpfem.post import box_lengths, box_measures

L0 = np.array([1.2, 1.0, 0.9])          # mm, a non-cubic cell
SOLID_VOLUME = 0.5                      # mm^3
ROUNDOFF = 1e-12                        # relative, float64 sums over ~1e3 samples


def path_from_law(E, T):
    """Lengths (mm) and compressive wall forces (N) that realise Hencky strains E and Kirchhoff T."""
    L = L0 * np.exp(-E)
    V = np.prod(L, axis=1)
    J = V / np.prod(L0)
    A = V[:, None] / L
    return L, (T / J[:, None]) * A


def linear_elastic(E, lam=300.0, mu=200.0):
    """Hencky–Kirchhoff isotropic linear elasticity T = lam tr(E) I + 2 mu E (MPa)."""
    return lam * E.sum(axis=1, keepdims=True) + 2.0 * mu * E


@pytest.mark.parametrize("strain_ratio", [0.0, 1.0 / 3.0, 1.0, -1.0 / 6.0])
def test_linear_elastic_work_and_complementary_work_are_half_T_dot_E(strain_ratio):
    # Stress linear in strain: Ω = Ω̄ = ½ T·E exactly, and the trapezoidal rule is exact too.
    E_a = np.linspace(0.0, 0.2, 41)
    E = np.column_stack([strain_ratio * E_a, strain_ratio * E_a, E_a])
    T = linear_elastic(E)
    m = box_measures(*path_from_law(E, T), SOLID_VOLUME)
    half = 0.5 * np.sum(T * E, axis=1)
    np.testing.assert_allclose(m["work"], half, rtol=ROUNDOFF, atol=1e-14)
    np.testing.assert_allclose(m["complementary_work"], half, rtol=ROUNDOFF, atol=1e-14)


def test_power_law_closed_die_work_converges_to_closed_form():
    # T_a = k E_a^n on a closed-die path (E_r = 0): Ω = k E^(n+1)/(n+1), Ω̄ = n k E^(n+1)/(n+1).
    # Trapezoid error <= (b-a) h^2 max|f''|/12 with f = k E^n; with 2001 samples of E in [0, 0.3]
    # this is < 1e-6 relative away from E = 0 (the singular f'' at 0 contributes O(h^(n+1))).
    k, n = 400.0, 2.5
    E_a = np.linspace(0.0, 0.3, 2001)
    E = np.column_stack([0 * E_a, 0 * E_a, E_a])
    T = np.column_stack([0.5 * k * E_a**n, 0.5 * k * E_a**n, k * E_a**n])   # lateral stress does no work
    m = box_measures(*path_from_law(E, T), SOLID_VOLUME)
    exact = k * E_a[-1] ** (n + 1) / (n + 1)
    assert m["work"][-1] == pytest.approx(exact, rel=1e-6)
    assert m["complementary_work"][-1] == pytest.approx(n * exact, rel=1e-6)
    assert np.all(m["strain_ratio"][1:] == 0.0)


def test_kirchhoff_is_J_times_cauchy_from_current_face_areas():
    # Hydrostatic Cauchy pressure p: F_i = p A_i (current areas) -> Σ_i = p, T_i = J p.
    E = np.array([[0.0, 0.0, 0.0], [0.05, 0.1, 0.2]])
    L = L0 * np.exp(-E)
    p = 30.0
    A = np.prod(L, axis=1)[:, None] / L
    m = box_measures(L, p * A, SOLID_VOLUME)
    J = np.exp(-E.sum(axis=1))
    np.testing.assert_allclose(m["Sigma"], p, rtol=ROUNDOFF)
    np.testing.assert_allclose(m["T"], np.repeat(J[:, None] * p, 3, axis=1), rtol=ROUNDOFF)
    np.testing.assert_allclose(m["J"], J, rtol=ROUNDOFF)
    np.testing.assert_allclose(m["E_v"], -np.log(J), rtol=ROUNDOFF, atol=1e-15)   # E_v = ln(V0/V)


def test_axisymmetric_measures_and_sign_convention():
    # Compression (shortening, pushing walls) is positive; T_h = (T_a + 2T_r)/3, T_e = |T_a - T_r|,
    # with r the mean of the two lateral axes; the axial axis can be any of the three.
    E = np.array([[0.0, 0.0, 0.0], [0.3, 0.02, 0.04]])
    T = np.array([[0.0, 0.0, 0.0], [50.0, 10.0, 14.0]])
    m = box_measures(*path_from_law(E, T), SOLID_VOLUME, axial_axis=0)
    assert m["E_a"][1] == pytest.approx(0.3, rel=ROUNDOFF) and m["E_r"][1] == pytest.approx(0.03, rel=ROUNDOFF)
    assert m["T_h"][1] == pytest.approx((50 + 2 * 12) / 3, rel=ROUNDOFF)
    assert m["T_e"][1] == pytest.approx(38.0, rel=ROUNDOFF)
    assert m["strain_ratio"][1] == pytest.approx(0.1, rel=ROUNDOFF)
    assert m["Sigma_h"][1] == pytest.approx(m["T_h"][1] / m["J"][1], rel=ROUNDOFF)


def test_relative_density_is_solid_over_box_volume():
    E = np.array([[0.0, 0.0, 0.0], [0.1, 0.1, 0.1]])
    L, F = path_from_law(E, np.zeros((2, 3)))
    m = box_measures(L, F, SOLID_VOLUME)
    D0 = SOLID_VOLUME / np.prod(L0)
    np.testing.assert_allclose(m["relative_density"], [D0, D0 * np.exp(0.3)], rtol=ROUNDOFF)


def test_box_lengths_from_wall_positions():
    lower = np.array([[0.0, -1.0, 2.0]])
    upper = np.array([[1.5, 1.0, 2.25]])
    np.testing.assert_allclose(box_lengths(lower, upper), [[1.5, 2.0, 0.25]])
    with pytest.raises(InputError, match="wall positions"):
        box_lengths(upper, lower)


@pytest.mark.parametrize("bad", ["shape", "negative", "axis"])
def test_bad_input_names_the_field(bad):
    L, F = path_from_law(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(InputError) as err:
        if bad == "shape":
            box_measures(L, F[:, :2], SOLID_VOLUME)
        elif bad == "negative":
            box_measures(-L, F, SOLID_VOLUME)
        else:
            box_measures(L, F, SOLID_VOLUME, axial_axis=3)
    assert err.value.field in ("wall_forces", "lengths", "axial_axis")
    assert err.value.fix
