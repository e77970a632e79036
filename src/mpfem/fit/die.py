r"""Instrumented-die reduction (thesis ch. 4) and Drucker–Prager-cap parameters (thesis §2.3.2.3).

Die reduction
-------------
Axial stresses at the punches :math:`\sigma_T = F_T/A`, :math:`\sigma_B = F_B/A`,
:math:`A = \pi D^2/4` (eq. 4-1); the Janssen–Walker average
:math:`\bar\sigma_z = (\sigma_T - \sigma_B)/\ln(\sigma_T/\sigma_B)` (eq. 4-2), which is the exact
mean over the height of :math:`\sigma_z(z) = \sigma_T e^{-4\mu K z/D}`. Compact height
:math:`H = H_0 - d` from the top-punch displacement d (compliance-corrected), density
:math:`\rho = m/(A H)`, logarithmic axial strain :math:`\varepsilon_z = \ln(H_0/H)`
(compressive positive). Wall friction from the axial force balance of the compact,

.. math:: F_T - F_B = \mu\, \bar\sigma_r\, \pi D H
    \quad\Rightarrow\quad \mu = \frac{D (\sigma_T - \sigma_B)}{4 H \bar\sigma_r},

with :math:`\bar\sigma_r` the mean radial (wall) stress; for a Janssen stress field with
:math:`\sigma_r = K\sigma_z` this is identical to :math:`\mu = D\ln(\sigma_T/\sigma_B)/(4HK)`,
:math:`K = \bar\sigma_r/\bar\sigma_z`.

DPC
---
Shear line :math:`q = p\tan\beta + d` through the uniaxial-compression point
:math:`(\sigma_c/3, \sigma_c)` and the centre of a diametrical-compression disc
:math:`(2\sigma_d/3, \sqrt{13}\sigma_d)` gives eq. 2-20,
:math:`d = \sigma_c\sigma_d(\sqrt{13}-2)/(\sigma_c - 2\sigma_d)`,
:math:`\tan\beta = 3(\sigma_c - d)/\sigma_c`. The cap (eq. 2-22)

.. math:: F_c = \sqrt{(p-p_a)^2 + \left(\frac{Rq}{\xi}\right)^2} - R(d + p_a\tan\beta) = 0,
    \qquad \xi = 1 + \alpha - \alpha/\cos\beta,

with :math:`p_b = p_a + R(d + p_a\tan\beta)` (eq. 2-25). An instrumented die gives (p, q) along
closed-die loading; with a fixed eccentricity R each point gives :math:`p_b`; otherwise normality
with zero radial (plastic) strain, :math:`d\varepsilon_q/d\varepsilon_v = 2/3`, i.e.
:math:`(R^2 q/\xi^2)/(p - p_a) = 2/3`, fixes R and :math:`p_a` at each point (a quadratic in
:math:`R^2`). The hardening curve is :math:`p_b(\varepsilon_v^p)` with
:math:`\varepsilon_v^p = \ln(\rho/\rho_{in})` (eq. 2-27; this takes the whole volumetric strain as
plastic, as the thesis does).

Units: mm, N, MPa, t (mass), t/mm³ (density). Compressive stress positive.
"""

from __future__ import annotations

import numpy as np

from mpfem.errors import InputError

#: Below this |σT/σB − 1| the Janssen–Walker mean uses its series (relative error < 1e-16).
JW_SERIES_THRESHOLD = 1e-8


def _arr(x, name):
    a = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(a)):
        raise InputError(name, "contains NaN or inf", "remove or fill the bad samples")
    return a


def janssen_walker_mean(sigma_top, sigma_bottom) -> np.ndarray:
    """Janssen–Walker mean axial stress (σT − σB)/ln(σT/σB) in MPa (thesis eq. 4-2).

    Equal to σT where σT = σB (the limit); zero where either is zero. Requires σT ≥ σB ≥ 0.
    """
    sT, sB = np.broadcast_arrays(_arr(sigma_top, "sigma_top"), _arr(sigma_bottom, "sigma_bottom"))
    if np.any(sB < 0) or np.any(sT < sB):
        raise InputError("punch stresses", "need sigma_top >= sigma_bottom >= 0 (compressive positive)",
                         "check that top and bottom forces are not swapped and are compressive positive")
    out = np.zeros(sT.shape)
    pos = sB > 0
    x = sT[pos] / sB[pos]
    log_x = np.log(x)
    # (x - 1)/ln x -> 1 as x -> 1; use the series 1 + (x - 1)/2 where ln x underflows the quotient.
    near = np.abs(x - 1.0) < JW_SERIES_THRESHOLD
    mean = np.where(near, 1.0 + 0.5 * (x - 1.0), (x - 1.0) / np.where(near, 1.0, log_x))
    out[pos] = sB[pos] * mean
    return out


def analyse_die(displacement, top_force, bottom_force, radial_stress, diameter: float,
                fill_height: float, mass: float, solid_density: float | None = None,
                compliance=None) -> dict[str, np.ndarray]:
    """Reduce an instrumented-die test to stresses, density, strain and wall friction.

    Parameters
    ----------
    displacement : array, mm
        Top-punch displacement from the fill position (compressive positive).
    top_force, bottom_force : arrays, N
        Punch forces, compressive positive.
    radial_stress : array (n,) or (n, k), MPa
        Radial (wall) stress; k sensors are averaged into the mean wall stress.
    diameter : float, mm
        Die diameter D.
    fill_height : float, mm
        Compact height H0 at zero displacement.
    mass : float, t
        Powder mass (1 g = 1e-6 t).
    solid_density : float, t/mm³, optional
        For the relative density.
    compliance : ComplianceCurve, optional
        If given, the displacement is corrected by ``compliance.correct(displacement, top_force)``.

    Returns
    -------
    dict with ``sigma_top``, ``sigma_bottom``, ``sigma_axial`` (Janssen–Walker mean),
    ``sigma_radial`` (MPa); ``p``, ``q`` (MPa, eqs. 2-23/2-24 with the mean axial stress);
    ``height`` (mm), ``density`` (t/mm³), ``relative_density`` (if ``solid_density``),
    ``axial_strain`` (ln(H0/H)), ``stress_ratio`` (σr/σz), ``friction`` (μ, NaN where the radial
    stress is zero).
    """
    d = _arr(displacement, "displacement")
    FT = _arr(top_force, "top_force")
    FB = _arr(bottom_force, "bottom_force")
    sr = _arr(radial_stress, "radial_stress")
    if sr.ndim == 2:
        sr = sr.mean(axis=1)
    if not (d.shape == FT.shape == FB.shape == sr.shape):
        raise InputError("die data", f"lengths differ: displacement {d.shape}, forces {FT.shape}/{FB.shape}, "
                         f"radial stress {sr.shape}", "give one sample of each per time")
    for name, v in (("diameter", diameter), ("fill_height", fill_height), ("mass", mass)):
        if not (np.isfinite(v) and v > 0):
            raise InputError(name, f"{v!r} is not positive", "diameter/height in mm, mass in t")
    if compliance is not None:
        d = compliance.correct(d, FT)
    area = np.pi * diameter**2 / 4.0
    height = fill_height - d
    if np.any(height <= 0):
        raise InputError("displacement", f"exceeds the fill height {fill_height} mm",
                         "check the zero of the displacement and the fill height")
    sT, sB = FT / area, FB / area
    s_ax = janssen_walker_mean(sT, sB)
    with np.errstate(divide="ignore", invalid="ignore"):
        mu = np.where(sr > 0, diameter * (sT - sB) / (4.0 * height * np.where(sr > 0, sr, 1.0)), np.nan)
        ratio = np.where(s_ax > 0, sr / np.where(s_ax > 0, s_ax, 1.0), np.nan)
    out = {
        "sigma_top": sT, "sigma_bottom": sB, "sigma_axial": s_ax, "sigma_radial": sr,
        "p": (s_ax + 2.0 * sr) / 3.0, "q": np.abs(s_ax - sr),
        "height": height, "density": mass / (area * height), "axial_strain": np.log(fill_height / height),
        "stress_ratio": ratio, "friction": mu,
    }
    if solid_density is not None:
        out["relative_density"] = out["density"] / solid_density
    return out


def uniaxial_strength(force, diameter) -> np.ndarray:
    """σc = 4 F / (π D²), MPa (thesis eq. 2-21; F in N, D in mm)."""
    return 4.0 * np.asarray(force, dtype=float) / (np.pi * np.asarray(diameter, dtype=float) ** 2)


def diametrical_strength(force, diameter, thickness) -> np.ndarray:
    """σd = 2 F / (π D t), MPa (thesis eq. 2-21; F in N, D and t in mm)."""
    return 2.0 * np.asarray(force, dtype=float) / (np.pi * np.asarray(diameter, dtype=float)
                                                   * np.asarray(thickness, dtype=float))


def dpc_shear_line(sigma_c, sigma_d) -> tuple[np.ndarray, np.ndarray]:
    """Cohesion d (MPa) and tan β of the DPC shear line from σc and σd (thesis eq. 2-20).

    Requires σc > 2σd (otherwise the line through the two points has no positive cohesion).
    """
    sc = np.asarray(sigma_c, dtype=float)
    sd = np.asarray(sigma_d, dtype=float)
    if np.any(sc <= 0) or np.any(sd <= 0):
        raise InputError("sigma_c/sigma_d", "must be positive strengths in MPa", "check the break forces")
    if np.any(sc <= 2.0 * sd):
        raise InputError("sigma_c/sigma_d", "need sigma_c > 2 sigma_d for eq. 2-20",
                         "check that the uniaxial and diametrical strengths are not swapped")
    d = sc * sd * (np.sqrt(13.0) - 2.0) / (sc - 2.0 * sd)
    return d, 3.0 * (sc - d) / sc


def _xi(tan_beta, alpha):
    cos_beta = 1.0 / np.sqrt(1.0 + np.asarray(tan_beta, dtype=float) ** 2)
    return 1.0 + alpha - alpha / cos_beta


def dpc_cap(p, q, d, tan_beta, eccentricity=None, alpha: float = 0.0) -> dict[str, np.ndarray]:
    """Cap parameters from points (p, q) on the cap, e.g. an instrumented-die curve.

    Parameters
    ----------
    p, q : arrays, MPa
        Hydrostatic and von Mises stress of the loading points (compressive positive).
    d, tan_beta : float or arrays
        Shear line (see :func:`dpc_shear_line`), possibly density dependent.
    eccentricity : float or array, optional
        Cap eccentricity R. If omitted, R is found at each point from closed-die normality
        (zero radial plastic strain, dε_q/dε_v = 2/3); this assumes the points are closed-die.
    alpha : float
        Transition-surface parameter α (0.01–0.05 typical, 0 = none).

    Returns
    -------
    dict with ``R`` (eccentricity), ``p_a`` and ``p_b`` (MPa, eq. 2-25). Points for which no cap
    through them exists (on or above the shear line) get NaN.
    """
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    p, q, d, tb = np.broadcast_arrays(p, q, np.asarray(d, dtype=float), np.asarray(tan_beta, dtype=float))
    xi = _xi(tb, alpha)
    k = d + p * tb
    if eccentricity is None:
        # Normality: p - p_a = 3 R^2 q / (2 xi^2); with F_c = 0 this is m^2 u^2 - (s + 2 k m) u + (k^2 - t) = 0
        # in u = R^2, with m = 3 q tanβ / (2 xi^2), s = 9 q^2 / (4 xi^4), t = q^2 / xi^2.
        m = 1.5 * q * tb / xi**2
        s = 2.25 * q**2 / xi**4
        t = q**2 / xi**2
        a, b, c = m**2, s + 2.0 * k * m, k**2 - t
        disc = b**2 - 4.0 * a * c
        with np.errstate(invalid="ignore", divide="ignore"):
            u = 2.0 * c / (b + np.sqrt(np.where(disc >= 0, disc, np.nan)))  # the smaller root
        ok = (c > 0) & (u > 0)
        u = np.where(ok, u, np.nan)
        R = np.sqrt(u)
        pa = p - 1.5 * u * q / xi**2
    else:
        R = np.broadcast_to(np.asarray(eccentricity, dtype=float), p.shape)
        if np.any(R <= 0):
            raise InputError("eccentricity", "must be positive", "give the cap eccentricity R > 0")
        # (p - pa)^2 + (R q / xi)^2 = R^2 (d + pa tanβ)^2, the root with pa < p.
        A2 = 1.0 - (R * tb) ** 2
        B2 = -2.0 * p - 2.0 * R**2 * d * tb
        C2 = p**2 + (R * q / xi) ** 2 - (R * d) ** 2
        with np.errstate(invalid="ignore", divide="ignore"):
            disc = np.where(B2**2 - 4 * A2 * C2 >= 0, B2**2 - 4 * A2 * C2, np.nan)
            roots = np.stack([(-B2 - np.sqrt(disc)) / (2 * A2), (-B2 + np.sqrt(disc)) / (2 * A2)])
            lin = np.abs(A2) < 1e-14
            roots = np.where(lin, -C2 / np.where(lin, B2, 1.0), roots)
        valid = (roots < p) & (d + roots * tb > 0)
        pa = np.where(valid[1], roots[1], np.where(valid[0], roots[0], np.nan))
    pb = pa + R * (d + pa * tb)
    return {"R": R, "p_a": pa, "p_b": pb}


def volumetric_plastic_strain(relative_density, initial_relative_density) -> np.ndarray:
    """ε_v^p = ln(ρ_r / ρ_in) (thesis eq. 2-27), compressive positive."""
    return np.log(np.asarray(relative_density, dtype=float) / initial_relative_density)


def dpc_hardening(die: dict, d, tan_beta, initial_relative_density: float, eccentricity=None,
                  alpha: float = 0.0) -> dict[str, np.ndarray]:
    """Cap eccentricity and hydrostatic yield p_b(ε_v^p) from a reduced instrumented-die test.

    ``die``: the dict of :func:`analyse_die` (needs ``p``, ``q`` and ``relative_density``, i.e.
    call it with ``solid_density``); ``d`` (MPa), ``tan_beta``: the shear line; the initial
    relative density ρ_in of eq. 2-27. Returns ``eps_v_p``, ``R``, ``p_a``, ``p_b`` (MPa) per
    sample; samples with no cap through them (e.g. the first, elastic ones) are NaN.
    """
    if "relative_density" not in die:
        raise InputError("die", "has no relative_density", "call analyse_die with solid_density")
    cap = dpc_cap(die["p"], die["q"], d, tan_beta, eccentricity=eccentricity, alpha=alpha)
    cap["eps_v_p"] = volumetric_plastic_strain(die["relative_density"], initial_relative_density)
    return cap
