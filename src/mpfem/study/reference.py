"""Analytical reference solutions (thesis ch. 3, DESIGN.md "Analytical anchors").

Hertz, sphere of radius R on a rigid plane under force N (E* = E / (1 - nu^2))::

    N(delta) = 4/3 E* sqrt(R) delta^(3/2)      approach delta per contact (mm)
    a = sqrt(R delta)                            contact radius (mm)
    p0 = 3 N / (2 pi a^2)                        peak pressure (MPa)

Two identical spheres: R* = R / 2 and E* = E / (2 (1 - nu^2)); delta is the approach of centres.
"""

from __future__ import annotations

import numpy as np

from mpfem.fit.calibrate import platen_centre_compliance  # noqa: F401  (the finite-sphere term, re-exported)


def plane_strain_modulus(E: float, nu: float) -> float:
    return E / (1.0 - nu * nu)


def hertz_force(delta, radius: float, E: float, nu: float, rigid_partner: bool = True):
    """Hertz force (N) at approach ``delta`` (mm) of a sphere on a rigid plane
    (``rigid_partner``) or of two identical spheres (approach of centres)."""
    delta = np.clip(np.asarray(delta, dtype=np.float64), 0.0, None)
    Es = plane_strain_modulus(E, nu)
    R_eff, E_eff = (radius, Es) if rigid_partner else (radius / 2.0, Es / 2.0)
    return 4.0 / 3.0 * E_eff * np.sqrt(R_eff) * delta**1.5


def hertz_contact_radius(delta, radius: float, rigid_partner: bool = True):
    R_eff = radius if rigid_partner else radius / 2.0
    return np.sqrt(R_eff * np.clip(np.asarray(delta, dtype=np.float64), 0.0, None))


def hertz_approach_for_radius_ratio(ratio: float, radius: float, rigid_partner: bool = True) -> float:
    """Approach (mm) at which a / R reaches ``ratio``: delta = (ratio R)^2 / R_eff."""
    R_eff = radius if rigid_partner else radius / 2.0
    return (ratio * radius) ** 2 / R_eff


def platen_sphere_force(delta, radius: float, E: float, nu: float):
    """Force (N) on a sphere squeezed between two rigid platens, each moved by ``delta`` (mm)
    towards the centre: Hertz at each contact plus the finite-sphere compliance term of
    ``platen_centre_compliance`` (solves delta = delta_H(N) - c N on the rising branch)."""
    c = platen_centre_compliance(radius, E, nu)
    Es = plane_strain_modulus(E, nu)

    def approach(N):
        return (9.0 * N * N / (16.0 * radius * Es * Es)) ** (1.0 / 3.0) - c * N

    return _solve_force(delta, approach, lambda d: float(hertz_force(d, radius, E, nu)))


def pair_sphere_force(delta, radius: float, E: float, nu: float):
    """Force (N) between two equal spheres whose centres approach by ``delta`` (mm), each sphere
    loaded alike at both poles (the pair contact and a wall behind it, as in the Hertz pair).

    Hertz for the pair gives the approach of far-field points, delta_H = 2 delta_1 with delta_1
    the sphere-on-rigid-plane approach (equal spheres: flat contact, the same pressure). Each
    sphere's centre is only R from the contact and sees the far pole's load, so, as for the
    platen (``platen_centre_compliance``), each centre-to-contact distance shortens by
    delta_1 - c N: delta = delta_H(N) - 2 c N. Without the term, Hertz is 13 % softer at
    a/R = 0.2 for MCC."""
    c = platen_centre_compliance(radius, E, nu)
    E_eff = plane_strain_modulus(E, nu) / 2.0
    R_eff = radius / 2.0

    def approach(N):
        return (9.0 * N * N / (16.0 * R_eff * E_eff * E_eff)) ** (1.0 / 3.0) - 2.0 * c * N

    return _solve_force(delta, approach, lambda d: float(hertz_force(d, radius, E, nu, rigid_partner=False)))


def _solve_force(delta, approach, lower_bound):
    """N(delta) on the rising branch of approach(N) = delta, bracketed from the Hertz force."""
    from scipy.optimize import brentq

    out = []
    for d in np.atleast_1d(np.asarray(delta, dtype=np.float64)):
        if d <= 0:
            out.append(0.0)
            continue
        lo = lower_bound(d)
        hi = 2.0 * lo
        while approach(hi) < d:
            hi *= 2.0
            if hi > 1e6 * lo:
                raise ValueError(f"approach {d} mm is beyond the range of the finite-sphere correction")
        out.append(brentq(lambda N: approach(N) - d, lo, hi, xtol=1e-14 * hi, rtol=1e-12))
    out = np.asarray(out)
    return out if np.ndim(delta) else float(out[0])
