"""Element quality measures against their closed forms."""

import numpy as np

from mpfem.mesh.core import oriented
from mpfem.mesh.quality import tet_quality

REGULAR_DIHEDRAL_DEG = np.degrees(np.arccos(1.0 / 3.0))  # 70.5288 deg
EXACT = 1e-12  # the measures are closed-form: only round-off separates them from the analytic value


def _one(points):
    points = np.asarray(points, dtype=float)
    return tet_quality(points, oriented(points, np.array([[0, 1, 2, 3]])))


def test_regular_tet_has_unit_radius_ratio_and_aspect_and_70_53_degree_dihedrals():
    q = _one([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    assert abs(q["radius_ratio"][0] - 1.0) < EXACT
    assert abs(q["aspect_ratio"][0] - 1.0) < EXACT
    assert np.allclose(q["dihedral"], REGULAR_DIHEDRAL_DEG, atol=1e-9)


def test_right_corner_tet_matches_its_closed_form():
    # corner tet (0, e1, e2, e3): V = 1/6, faces 3 x 1/2 + sqrt(3)/2, r_in = 1 / (3 + sqrt 3),
    # circumradius sqrt(3)/2  =>  eta = 3 r_in / R = 2 sqrt(3) / (3 + sqrt(3)) = 0.7321
    q = _one([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    eta = 3.0 / (3.0 + np.sqrt(3.0)) / (np.sqrt(3.0) / 2.0)
    assert abs(q["radius_ratio"][0] - eta) < EXACT
    # dihedrals: three right angles along the axes, three of arccos(1/sqrt 3) = 54.74 deg
    assert np.allclose(np.sort(q["dihedral"][0]), [54.7356103] * 3 + [90.0] * 3, atol=1e-6)


def test_sliver_has_near_zero_radius_ratio():
    # four nearly coplanar points (a square lifted by 1e-3 at two opposite corners)
    q = _one([[0, 0, 0], [1, 0, 1e-3], [1, 1, 0], [0, 1, 1e-3]])
    assert q["radius_ratio"][0] < 1e-2
    assert q["dihedral"].max() > 179.0
