"""Analytical reference solutions (thesis ch. 3, DESIGN.md "Analytical anchors").

Hertz, sphere of radius R on a rigid plane under force N (E* = E / (1 - nu^2))::

    N(delta) = 4/3 E* sqrt(R) delta^(3/2)      approach delta per contact (mm)
    a = sqrt(R delta)                            contact radius (mm)
    p0 = 3 N / (2 pi a^2)                        peak pressure (MPa)

Two identical spheres: R* = R / 2 and E* = E / (2 (1 - nu^2)); delta is the approach of centres.
"""

from __future__ import annotations

import numpy as np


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
