"""Per-particle measures of a multi-particle state (numpy and three numba passes on plain arrays).

Everything goes in as arrays, so the same functions serve mpfem's own runs and other codes'
output (element tables exported from Abaqus or LS-DYNA):

- :func:`element_volumes` — deformed tet volumes (mm^3).
- :func:`particle_measures` — per particle: centroid, deformed volume, the particle stress
  (volume average of the element Cauchy stresses), its mean and von Mises stress, the
  volume-averaged equivalent plastic strain.
- :class:`ParticleSums` — the same, added element range by range; J2 elements straight from
  their state (the stored Kirchhoff deviator and the mean stress, no element stresses).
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

from mpfem.post._kernels import j2_particle_sums, particle_sums, triangle_area_sums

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
    sums = ParticleSums(_bins(elem_part, n_parts))
    sums.add_elements(0, tets.shape[0], x, tets, elem_part, v, stress, eqps)
    return sums.measures(stress is not None, eqps is not None)


class ParticleSums:
    """The per-particle sums of the particle measures (``post._kernels``), added element range by
    element range, then turned into the measures of ``particle_measures`` by ``measures``.

    ``add_elements`` takes element Cauchy stresses (m, 6); ``add_j2`` reads a J2 element group's
    state instead (the stored Kirchhoff deviator tau', the mean stress and eqps: no (m, 6)
    array, no J for the deviator, ``_kernels.j2_particle_sums``). Sums (P = ``n_bins``):
    ``volume`` (P,) mm^3, ``centroid`` (P, 3) mm^4, ``stress`` (P, 6) N mm (sum v sigma, less the
    mean part that ``add_j2`` keeps in ``mean``), ``mean`` (P,) N mm (sum v p_e of J2 elements),
    ``eqps`` (P,) mm^3. Ranges added in element order give the particles the element order's sums.
    """

    def __init__(self, n_bins: int):
        self.volume, self.centroid, self.eqps = np.zeros(n_bins), np.zeros((n_bins, 3)), np.zeros(n_bins)
        self.stress, self.mean = np.zeros((n_bins, 6)), np.zeros(n_bins)

    def add_elements(self, e0: int, e1: int, x: np.ndarray, tets: np.ndarray, elem_part: np.ndarray,
                     element_volume: np.ndarray, stress: np.ndarray | None = None, eqps: np.ndarray | None = None):
        """Elements e0 <= e < e1 with (m,) volumes (mm^3), (m, 6) Cauchy stresses (MPa) and (m,)
        eqps (either may be None: its sums are left alone)."""
        particle_sums(int(e0), int(e1), _f64(x), np.ascontiguousarray(tets), np.ascontiguousarray(elem_part),
                      _f64(element_volume), _EMPTY_STRESS if stress is None else _f64(stress),
                      _EMPTY if eqps is None else _f64(eqps), self.volume, self.centroid, self.stress, self.eqps)

    def add_j2(self, e0: int, e1: int, x: np.ndarray, tets: np.ndarray, elem_part: np.ndarray,
               element_volume: np.ndarray, volume0: np.ndarray, statevars: np.ndarray, eqps_slot: int,
               elem_K: tuple[np.ndarray, np.ndarray], nodal_pressure: np.ndarray | None = None):
        """J2 elements e0 <= e < e1 from their state: ``statevars`` (e1 - e0, n) with tau' (MPa)
        in columns 0..5 and eqps in ``eqps_slot``; (m,) current and reference volumes (mm^3);
        ``elem_K`` (elem_mat (m,), mat_K (materials,) MPa) the bulk moduli; ``nodal_pressure``
        (n,) MPa: the element's mean stress is the mean of its four nodes' (tet4-anp), None:
        K ln J / J of its own J = v / V0 (plain tet)."""
        elem_mat, mat_K = elem_K
        anp = nodal_pressure is not None
        j2_particle_sums(int(e0), int(e1), _f64(x), np.ascontiguousarray(tets), np.ascontiguousarray(elem_part),
                         _f64(element_volume), _f64(volume0), _f64(statevars), int(eqps_slot), 1 if anp else 0,
                         np.ascontiguousarray(elem_mat), _f64(mat_K), _f64(nodal_pressure) if anp else _EMPTY,
                         self.volume, self.centroid, self.stress, self.mean, self.eqps)

    def measures(self, with_stress: bool = True, with_eqps: bool = True) -> dict:
        """{centroid (P, 3), volume (P,)} and, as asked, {stress (P, 6), mean_stress, von_mises
        (P,) MPa} and {equivalent_plastic_strain (P,)}: the sums over the particle volume."""
        vol = self.volume
        safe = np.where(vol > 0, vol, 1.0)
        out = {"centroid": self.centroid / safe[:, None], "volume": vol}
        if with_stress:
            total = self.stress.copy()
            total[:, :3] += self.mean[:, None]
            avg = total / safe[:, None]
            out.update({"stress": avg, "mean_stress": mean_stress(avg), "von_mises": von_mises(avg)})
        if with_eqps:
            out["equivalent_plastic_strain"] = self.eqps / safe
        return out


def _f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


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
