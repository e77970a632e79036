"""Per-particle measures of a multi-particle state (numpy and two numba passes on plain arrays).

Everything goes in as arrays, so the same functions serve mpfem's own runs and other codes'
output (element tables exported from Abaqus or LS-DYNA):

- :func:`element_volumes` — deformed tet volumes (mm^3).
- :func:`particle_measures` — per particle: centroid, deformed volume, the particle stress
  (volume average of the element Cauchy stresses), its mean and von Mises stress, the
  volume-averaged equivalent plastic strain.
- :func:`contact_measures` — per particle from the touching pairs: coordination number,
  total contact area, largest contact force.
- :func:`surface_areas` — current surface area of each particle (for the contact area fraction).
- :func:`mean_stress`, :func:`von_mises` — invariants of (m, 6) stresses.

Conventions: stresses (m, 6) in the order (xx, yy, zz, xy, yz, zx), MPa, tension positive (the
solver's sign; ``mean_stress`` is therefore negative in compaction); part ids 0 .. P-1.

The particle stress is the volume average (1 / V_p) sum_e sigma_e v_e over the particle's
elements; in static equilibrium it equals the average-stress theorem's boundary form
(1 / V_p) sum_c x_c (x) f_c over the contact forces on the particle.
"""

from __future__ import annotations

import numpy as np

from mpfem.post._kernels import particle_sums, triangle_area_sums

#: Quantities of ``particle_measures`` and ``contact_measures`` written per history row
#: (/history/particles/<name>, docs/hdf5.md) and their units.
PARTICLE_QUANTITIES = {
    "centroid": "mm", "volume": "mm^3", "mean_stress": "MPa", "von_mises": "MPa",
    "equivalent_plastic_strain": "-", "coordination": "-", "contact_area": "mm^2",
    "max_contact_force": "N",
}


def element_volumes(x: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """(m,) volume of every tet at positions x (mm^3; positive for the mesh's orientation)."""
    p = x[tets]
    return np.einsum("ij,ij->i", p[:, 1] - p[:, 0], np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0])) / 6.0


def mean_stress(stress: np.ndarray) -> np.ndarray:
    """(m,) sigma_m = tr(sigma) / 3 (MPa)."""
    return stress[..., :3].mean(axis=-1)


def von_mises(stress: np.ndarray) -> np.ndarray:
    """(m,) sqrt(3/2 s:s), s the deviator of (m, 6) stresses (MPa)."""
    s = np.array(stress, dtype=np.float64, copy=True)
    s[..., :3] -= s[..., :3].mean(axis=-1, keepdims=True)
    return np.sqrt(1.5 * (np.sum(s[..., :3] ** 2, axis=-1) + 2.0 * np.sum(s[..., 3:] ** 2, axis=-1)))


def particle_measures(x: np.ndarray, tets: np.ndarray, elem_part: np.ndarray, n_parts: int,
                      stress: np.ndarray | None = None, eqps: np.ndarray | None = None,
                      element_volume: np.ndarray | None = None) -> dict:
    """Per-particle centroid (P, 3) mm, volume (P,) mm^3 and, with element ``stress`` (m, 6) and
    ``eqps`` (m,), the particle stress (P, 6), its mean_stress and von_mises (P,) MPa and the
    volume-averaged equivalent_plastic_strain (P,).

    The centroid is the volume-weighted mean of the element centroids (exact for the polyhedron
    the tets fill). ``element_volume``: the (m,) deformed tet volumes if already known.
    """
    v = element_volumes(x, tets) if element_volume is None else element_volume
    # one pass (post._kernels.particle_sums) with the bits of the numpy sums it replaced:
    # np.bincount(elem_part, weights=v * w) of the element centroids x[tets].mean(axis=1) (the
    # corners summed in order), the stresses and eqps (tests/post/test_particle_kernels.py)
    P = _bins(elem_part, n_parts)
    vol, centroid, stress_sum, eqps_sum = np.empty(P), np.empty((P, 3)), np.empty((P, 6)), np.empty(P)
    particle_sums(np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(tets), np.ascontiguousarray(elem_part),
                  np.ascontiguousarray(v, dtype=np.float64),
                  _EMPTY_STRESS if stress is None else np.ascontiguousarray(stress, dtype=np.float64),
                  _EMPTY if eqps is None else np.ascontiguousarray(eqps, dtype=np.float64),
                  vol, centroid, stress_sum, eqps_sum)
    safe = np.where(vol > 0, vol, 1.0)
    out = {"centroid": centroid / safe[:, None], "volume": vol}
    if stress is not None:
        avg = stress_sum / safe[:, None]
        out.update({"stress": avg, "mean_stress": mean_stress(avg), "von_mises": von_mises(avg)})
    if eqps is not None:
        out["equivalent_plastic_strain"] = eqps_sum / safe
    return out


#: stand-ins for a missing ``stress`` or ``eqps`` (no rows: their sums are skipped)
_EMPTY_STRESS = np.zeros((0, 6))
_EMPTY = np.zeros(0)


def _bins(part: np.ndarray, n_parts: int) -> int:
    """How many bins np.bincount(part, minlength=n_parts) has."""
    return max(int(n_parts), int(part.max()) + 1 if part.size else 0)


def contact_measures(part_a: np.ndarray, part_b: np.ndarray, normal_force: np.ndarray, area: np.ndarray,
                     n_parts: int) -> dict:
    """Per particle (P,) from the touching pairs (one row per pair, ``ParticleContact.particle_pairs``):
    coordination (number of pairs the particle is in with a positive normal force), contact_area
    (mm^2, sum over its pairs) and max_contact_force (N, largest normal force of its pairs)."""
    touching = normal_force > 0.0
    a, b = part_a[touching], part_b[touching]
    fn, ar = normal_force[touching], area[touching]
    both = np.concatenate([a, b])
    coordination = np.bincount(both, minlength=n_parts).astype(np.float64)
    contact_area = np.bincount(both, weights=np.concatenate([ar, ar]), minlength=n_parts)
    fmax = np.zeros(n_parts)
    np.maximum.at(fmax, both, np.concatenate([fn, fn]))
    return {"coordination": coordination, "contact_area": contact_area, "max_contact_force": fmax}


def surface_areas(x: np.ndarray, tris: np.ndarray, tri_part: np.ndarray, n_parts: int) -> np.ndarray:
    """(P,) current surface area of each particle (mm^2) from its boundary triangles: one pass
    (post._kernels.triangle_area_sums) with the bits of np.bincount(tri_part, weights=0.5 *
    np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=1)) over the corners p = x[tris]."""
    area = np.empty(_bins(tri_part, n_parts))
    triangle_area_sums(np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(tris),
                       np.ascontiguousarray(tri_part), area)
    return area


def enclosed_volumes(x: np.ndarray, tris: np.ndarray, tri_part: np.ndarray, n_parts: int) -> np.ndarray:
    """(P,) volume each particle's closed outward surface encloses (divergence theorem,
    V = sum_t x_0 . (x_1 x x_2) / 6), mm^3: a second path to the particle volume, from the
    surface alone."""
    p = x[tris]
    v = np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])) / 6.0
    return np.bincount(tri_part, weights=v, minlength=n_parts)
