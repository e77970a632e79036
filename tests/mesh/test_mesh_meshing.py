"""gmsh meshing of closed surfaces: convergence to the sphere, orientation, quality, pools, refinement."""

import numpy as np
import pytest

from mpfem.mesh.core import boundary_faces
from mpfem.mesh.meshing import mesh_surface, mesh_surfaces
from mesh_helpers import icosphere

R = 0.45  # mm, an MCC granule
#: The reference surface (icosphere level 5, 20 480 triangles) is itself within 0.1 % of the
#: sphere's volume, below every error measured here.
REFERENCE_LEVEL = 5


def _area(points, tris):
    t = points[tris]
    return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum()


def test_sphere_volume_and_area_converge_at_second_order():
    """An inscribed polyhedron of edge h misses the sphere by O(h^2 / R) in radius, so the volume
    and area errors fall as h^2: halving h twice must shrink them by about 16."""
    v, f = icosphere(REFERENCE_LEVEL, R)
    sizes = np.array([R / 2, R / 4, R / 8])
    vol_err, area_err = [], []
    for h in sizes:
        m = mesh_surface(v, f, h).mesh
        vol_err.append(abs(m.volume() / (4 / 3 * np.pi * R ** 3) - 1))
        area_err.append(abs(_area(m.points, boundary_faces(m.tets)[0]) / (4 * np.pi * R ** 2) - 1))
    vol_err, area_err = np.array(vol_err), np.array(area_err)
    assert np.all(np.diff(vol_err) < 0) and np.all(np.diff(area_err) < 0)
    slope_v = np.polyfit(np.log(sizes), np.log(vol_err), 1)[0]
    slope_a = np.polyfit(np.log(sizes), np.log(area_err), 1)[0]
    # order 2 expected; +-0.5 allows for gmsh's irregular surface triangles at the coarsest size
    assert 1.5 < slope_v < 2.5 and 1.5 < slope_a < 2.5, (slope_v, slope_a)
    assert vol_err[-1] < 0.01 and area_err[-1] < 0.01


def test_meshes_are_positively_oriented_and_of_bounded_quality():
    v, f = icosphere(4, R)
    p = mesh_surface(v, f, R / 4)
    assert np.all(p.mesh.volumes() > 0)
    # Delaunay + gmsh optimisation: no sliver below eta = 0.1 on a sphere (typically ~0.3)
    assert p.quality.min_radius_ratio > 0.1
    assert p.quality.min_dihedral_deg > 5.0


def test_kept_surface_is_the_tet_boundary_node_for_node():
    v, f = icosphere(2, R)
    p = mesh_surface(v, f, 0.15, remesh=False)
    tris = boundary_faces(p.mesh.tets)[0]
    assert len(tris) == len(f)
    assert abs(p.volume_change) < 1e-12  # same boundary => same enclosed volume


def test_pool_gives_the_same_meshes_as_one_process():
    surfaces = [icosphere(2, R, c) for c in ([0, 0, 0], [1, 0, 0], [0, 1, 0])]
    one = mesh_surfaces(surfaces, 0.15, workers=1)
    two = mesh_surfaces(surfaces, 0.15, workers=2)
    for a, b in zip(one, two):
        assert np.array_equal(a.mesh.tets, b.mesh.tets) and np.array_equal(a.mesh.points, b.mesh.points)


def test_contact_refinement_makes_elements_smaller_near_the_neighbour():
    gap = 0.02
    a = icosphere(4, R, [0, 0, 0])
    b = icosphere(4, R, [2 * R + gap, 0, 0])
    size, fine = 0.2, 0.05
    m = mesh_surfaces([a, b], size, refine_contacts=True, refine_size=fine, refine_distance=0.2, workers=1)[0].mesh
    tris = boundary_faces(m.tets)[0]
    t = m.points[tris]
    edge = np.linalg.norm(t - np.roll(t, 1, axis=1), axis=2).mean(axis=1)
    x = t[:, :, 0].mean(axis=1)
    near, far = edge[x > R - 0.05].mean(), edge[x < -R + 0.1].mean()
    assert near < 0.5 * far, (near, far)


def test_bad_size_and_open_surface_are_refused():
    from mpfem.errors import InputError

    v, f = icosphere(2, R)
    with pytest.raises(InputError, match="positive"):
        mesh_surface(v, f, 0.0)
    with pytest.raises(InputError, match="positive volume"):
        mesh_surface(v, f[:, ::-1], 0.1)


def test_volume_restoring_offset_gives_the_surface_volume():
    """Remeshing at h = 0.3 R loses ~3 % of the volume to chords; the boundary offset restores it.
    Two passes leave the square of the first pass's relative error (~1e-3): < 1e-4."""
    v, f = icosphere(4, R)
    plain = mesh_surface(v, f, 0.3 * R)
    kept = mesh_surface(v, f, 0.3 * R, preserve_volume=True)
    assert plain.volume_change < -0.01
    assert abs(kept.volume_change) < 1e-4
    assert np.array_equal(kept.mesh.tets, plain.mesh.tets) and np.all(kept.mesh.volumes() > 0)
