r"""Macroscopic measures of a compacted unit cell (a box of six walls).

Pure numpy, so the same functions serve mpfem's own histories and other codes' output (wall
positions and reaction forces exported from Abaqus, for instance).

Sign convention
---------------
Compaction practice, as in the thesis table: **compressive stress and compressive (shortening)
strain are positive**. With box edge lengths :math:`L_i` (mm) and the normal wall reaction
:math:`F_i` (N, positive when the walls push on the powder):

.. math::

    E_i = \ln(L_{i0} / L_i), \qquad
    \Sigma_i = F_i / A_i,\ A_i = \prod_{j \ne i} L_j, \qquad
    J = V / V_0 = \prod_i L_i / L_{i0}, \qquad
    T_i = J\,\Sigma_i,

    T_h = (T_a + 2 T_r)/3, \qquad T_e = |T_a - T_r|, \qquad
    \Omega = \int \sum_i T_i\, dE_i, \qquad \bar\Omega = \sum_i T_i E_i - \Omega.

``a`` is the axial axis and ``r`` the mean of the two lateral ("radial") axes. Work
:math:`\Omega` and complementary work :math:`\bar\Omega` are per unit *initial* volume, in
MJ/m³ = MPa = mJ/mm³; the integral is the cumulative trapezoidal rule over the samples given
(exact for a stress linear in strain between samples). The sign convention leaves
:math:`T_i\,dE_i` unchanged (both factors flip), so the work is the physical one.

Units: mm, N, MPa, mm³. Relative density is solid volume / box volume (dimensionless).
"""

from __future__ import annotations

import numpy as np

from mpfem.errors import InputError

#: Keys of the dictionary returned by :func:`box_measures`, with their units.
MEASURE_UNITS = {
    "L": "mm, (n, 3) box edge lengths",
    "E": "-, (n, 3) Hencky strains, compressive positive",
    "Sigma": "MPa, (n, 3) Cauchy stresses, compressive positive",
    "T": "MPa, (n, 3) Kirchhoff stresses, compressive positive",
    "E_a": "-, axial Hencky strain", "E_r": "-, mean lateral Hencky strain",
    "E_v": "-, volumetric Hencky strain E_a + 2 E_r = ln(V0/V)",
    "E_e": "-, effective strain 2/3 |E_a - E_r| (work conjugate of T_e)",
    "strain_ratio": "-, E_r / E_a (NaN where E_a = 0)",
    "Sigma_a": "MPa", "Sigma_r": "MPa", "Sigma_h": "MPa, (Sigma_a + 2 Sigma_r)/3",
    "Sigma_e": "MPa, |Sigma_a - Sigma_r|",
    "T_a": "MPa", "T_r": "MPa", "T_h": "MPa, (T_a + 2 T_r)/3", "T_e": "MPa, |T_a - T_r|",
    "J": "-, V / V0", "volume": "mm^3, box volume",
    "relative_density": "-, solid volume / box volume",
    "work": "MJ/m^3 = MPa, work per unit initial volume",
    "complementary_work": "MJ/m^3 = MPa, complementary work per unit initial volume",
}


def box_lengths(lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Box edge lengths (n, 3) in mm from the positions of the lower and upper walls per axis.

    ``lower``/``upper``: (n, 3) wall coordinates (mm) along x, y, z of the wall pair normal to
    each axis. Raises ``InputError`` if any length is not positive.
    """
    lo = np.asarray(lower, dtype=float)
    hi = np.asarray(upper, dtype=float)
    if lo.shape != hi.shape or lo.ndim != 2 or lo.shape[1] != 3:
        raise InputError("wall positions", f"shapes {lo.shape} and {hi.shape}",
                         "give lower and upper wall positions as (n, 3) arrays")
    lengths = hi - lo
    if np.any(lengths <= 0):
        raise InputError("wall positions", "an upper wall is at or below its lower wall",
                         "check the wall order (upper minus lower must be positive)")
    return lengths


def hydrostatic(axial: np.ndarray, radial: np.ndarray) -> np.ndarray:
    """Hydrostatic measure (a + 2 r)/3 of an axisymmetric state (same units as the inputs)."""
    return (np.asarray(axial, dtype=float) + 2.0 * np.asarray(radial, dtype=float)) / 3.0


def effective(axial: np.ndarray, radial: np.ndarray) -> np.ndarray:
    """Von Mises effective measure |a − r| of an axisymmetric stress state (same units)."""
    return np.abs(np.asarray(axial, dtype=float) - np.asarray(radial, dtype=float))


def box_measures(lengths: np.ndarray, wall_forces: np.ndarray, solid_volume: float,
                 axial_axis: int = 2, initial_lengths: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Macroscopic strains, stresses, density and work of a box-shaped cell along its history.

    Parameters
    ----------
    lengths : (n, 3) array, mm
        Box edge lengths L_i at each output time; row 0 is the reference state unless
        ``initial_lengths`` is given.
    wall_forces : (n, 3) array, N
        Normal reaction of the walls per axis, **compressive positive** (the force with which a
        wall pushes on the powder; average the two walls of an axis before calling).
    solid_volume : float, mm³
        Volume of the solid (all particles), for the relative density.
    axial_axis : int
        Index (0, 1, 2) of the axial direction; the other two are averaged into "radial".
    initial_lengths : (3,) array, mm, optional
        Reference lengths L_i0 if the history does not start in the reference state. The work
        integral still starts at the first sample (zero work there).

    Returns
    -------
    dict of numpy arrays, keys and units in :data:`MEASURE_UNITS`. Compressive stress and
    strain are positive; ``work`` and ``complementary_work`` are per unit initial volume
    (MJ/m³ = MPa).
    """
    L = np.asarray(lengths, dtype=float)
    F = np.asarray(wall_forces, dtype=float)
    if L.ndim != 2 or L.shape[1] != 3 or L.shape[0] < 1:
        raise InputError("lengths", f"shape {L.shape}", "give an (n, 3) array of box edge lengths in mm")
    if F.shape != L.shape:
        raise InputError("wall_forces", f"shape {F.shape} differs from lengths {L.shape}",
                         "give one normal reaction per axis and output time, (n, 3) in N")
    if not (np.all(np.isfinite(L)) and np.all(np.isfinite(F))):
        raise InputError("lengths/wall_forces", "contain NaN or inf", "remove the bad samples")
    if np.any(L <= 0):
        raise InputError("lengths", "a box edge length is zero or negative",
                         "lengths are wall separations in mm and must be positive")
    if axial_axis not in (0, 1, 2):
        raise InputError("axial_axis", f"{axial_axis!r} is not 0, 1 or 2", "use 0 (x), 1 (y) or 2 (z)")
    if not (np.isfinite(solid_volume) and solid_volume > 0):
        raise InputError("solid_volume", f"{solid_volume!r} is not a positive volume",
                         "give the particles' total volume in mm^3")
    L0 = L[0] if initial_lengths is None else np.asarray(initial_lengths, dtype=float)
    if L0.shape != (3,) or np.any(L0 <= 0):
        raise InputError("initial_lengths", f"{L0!r}", "give three positive lengths in mm")

    lateral = [i for i in range(3) if i != axial_axis]
    E = np.log(L0 / L)                      # compressive (shortening) positive
    volume = np.prod(L, axis=1)
    areas = volume[:, None] / L             # A_i = product of the two other edges
    Sigma = F / areas
    J = volume / np.prod(L0)
    T = J[:, None] * Sigma
    work = _work(T, E)
    complementary = np.sum(T * E, axis=1) - work

    E_a, E_r = E[:, axial_axis], E[:, lateral].mean(axis=1)
    S_a, S_r = Sigma[:, axial_axis], Sigma[:, lateral].mean(axis=1)
    T_a, T_r = T[:, axial_axis], T[:, lateral].mean(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(E_a != 0.0, E_r / np.where(E_a != 0.0, E_a, 1.0), np.nan)
    return {
        "L": L, "E": E, "Sigma": Sigma, "T": T,
        "E_a": E_a, "E_r": E_r, "E_v": E_a + 2.0 * E_r, "E_e": 2.0 / 3.0 * np.abs(E_a - E_r),
        "strain_ratio": ratio,
        "Sigma_a": S_a, "Sigma_r": S_r, "Sigma_h": hydrostatic(S_a, S_r), "Sigma_e": effective(S_a, S_r),
        "T_a": T_a, "T_r": T_r, "T_h": hydrostatic(T_a, T_r), "T_e": effective(T_a, T_r),
        "J": J, "volume": volume, "relative_density": solid_volume / volume,
        "work": work, "complementary_work": complementary,
    }


def _work(T: np.ndarray, E: np.ndarray) -> np.ndarray:
    """Ω_k = Σ_i ∫_0^k T_i dE_i by the trapezoidal rule (per unit initial volume, MPa)."""
    increments = np.sum(0.5 * (T[1:] + T[:-1]) * np.diff(E, axis=0), axis=1)
    out = np.zeros(T.shape[0])
    out[1:] = np.cumsum(increments)
    return out
