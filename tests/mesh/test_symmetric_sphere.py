"""The mirror-symmetric sphere (primitives.sphere(symmetric=True), lattice_packing(symmetric=True),
mpfem packing --lattice --symmetric): one gmsh octant reflected across the three coordinate planes.

References: the mesh's own reflections (node sets compared sorted), the inscribed polyhedron's
volume bounds (all surface nodes on the sphere, convexity checked node against face), the
Euler characteristic of a sphere, and the unsymmetric gmsh ball at the same target edge."""

import json
import math

import numpy as np
import pytest

from mpfem.errors import InputError
from mpfem.mesh.core import TET_FACES, boundary_faces, tet_volumes
from mpfem.mesh.lattice import lattice_packing
from mpfem.mesh.primitives import sphere
from mpfem.mesh.quality import quality_report

R = 0.5
SIZES = (0.25, 0.15)


@pytest.fixture(scope="module", params=SIZES)
def pair(request):
    h = request.param
    return h, sphere(R, h, symmetric=True), sphere(R, h)


def _sorted(points):
    return points[np.lexsort(points.T)]


def test_node_set_is_its_own_mirror_image_in_each_coordinate_plane(pair):
    _, mesh, _ = pair
    p = mesh.points
    for axis in range(3):
        mirrored = p.copy()
        mirrored[:, axis] *= -1.0
        assert np.abs(_sorted(p) - _sorted(mirrored + 0.0)).max() < 1e-12 * R
    # and the elements: each tet's mirror is a tet of the mesh (as a node set)
    key = {tuple(sorted(t)) for t in mesh.tets.tolist()}
    index = {tuple(x): k for k, x in enumerate(np.round(p / R, 12).tolist())}
    mirror_of = np.array([index[tuple(x)] for x in np.round(p * np.array([-1.0, 1.0, 1.0]) / R + 0.0, 12).tolist()])
    assert all(tuple(sorted(t)) in key for t in mirror_of[mesh.tets].tolist())


def test_positive_tets_conformal_and_a_closed_watertight_sphere(pair):
    _, mesh, _ = pair
    assert tet_volumes(mesh.points, mesh.tets).min() > 0.0
    faces = np.sort(mesh.tets[:, TET_FACES].reshape(-1, 3), axis=1)
    _, count = np.unique(faces, axis=0, return_counts=True)
    assert count.max() == 2  # no face held by three tets
    tri, _ = boundary_faces(mesh.tets)
    # conformal across the symmetry planes: no face left open there, every surface node on the sphere
    r = np.linalg.norm(mesh.points[np.unique(tri)], axis=1)
    assert np.allclose(r, R, rtol=1e-12, atol=0.0)
    edges = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    unique_edges, shared = np.unique(edges, axis=0, return_counts=True)
    assert np.all(shared == 2)  # watertight: every surface edge on exactly two surface triangles
    # one closed surface of genus 0: V - E + F = 2
    assert np.unique(tri).size - unique_edges.shape[0] + tri.shape[0] == 2


def _volume_bounds(mesh):
    """(lower, upper) of an inscribed convex polyhedron's volume: the ball of radius R (upper)
    and the ball of radius R - s inside every face plane (lower), s the largest sagitta
    R - sqrt(R^2 - rho^2) over the surface triangles of circumradius rho."""
    tri, _ = boundary_faces(mesh.tets)
    x = mesh.points[tri]
    a, b, c = (np.linalg.norm(x[:, i] - x[:, j], axis=1) for i, j in ((1, 2), (2, 0), (0, 1)))
    area = 0.5 * np.linalg.norm(np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), axis=1)
    rho = a * b * c / (4.0 * area)
    sagitta = R - math.sqrt(R**2 - float(rho.max()) ** 2)
    normal = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    nodes = mesh.points[np.unique(tri)]
    # convex: every surface node on the inner side of every face plane (round-off allowed)
    side = np.einsum("fk,nk->fn", normal, nodes) - np.einsum("fk,fk->f", normal, x[:, 0])[:, None]
    assert side.max() < 1e-12 * R
    ball = 4.0 / 3.0 * math.pi
    return ball * (R - sagitta) ** 3, ball * R**3


def test_volume_within_the_faceting_bound_and_like_the_gmsh_ball(pair):
    _, mesh, gmsh_ball = pair
    exact = 4.0 / 3.0 * math.pi * R**3
    v_sym = float(tet_volumes(mesh.points, mesh.tets).sum())
    v_gmsh = float(tet_volumes(gmsh_ball.points, gmsh_ball.tets).sum())
    lower, upper = _volume_bounds(mesh)
    assert lower < v_sym < upper
    # the same target edge: faceting alike. Measured deficits 5.3 % / 7.1 % (h 0.25), 2.4 % / 3.0 %
    # (h 0.15), the symmetric sphere the finer (the octant's arcs and plane faces carry nodes of
    # their own); 1.25: "no coarser than gmsh's ball" with room for gmsh version changes
    assert exact - v_sym < 1.25 * (exact - v_gmsh)


def test_quality_comparable_to_the_gmsh_ball(pair):
    _, mesh, gmsh_ball = pair
    q, g = quality_report(mesh), quality_report(gmsh_ball)
    # measured (h 0.25 / 0.15): min radius ratio 0.31 / 0.36 against 0.30 / 0.30, mean 0.74 / 0.77
    # against 0.80 / 0.77, min dihedral 16.5 / 15.5 deg against 14.0 / 14.9; "comparable": within
    # 15 % of gmsh's ball on each worst and mean figure
    assert q.min_radius_ratio > 0.85 * g.min_radius_ratio
    assert q.mean_radius_ratio > 0.85 * g.mean_radius_ratio
    assert q.min_dihedral_deg > 0.85 * g.min_dihedral_deg
    assert q.max_aspect_ratio < 1.15 * g.max_aspect_ratio


def test_centre_offset_surface_refinement_and_refinement_points_refused():
    mesh = sphere(R, 0.25, center=(1.0, 2.0, 3.0), symmetric=True)
    p = mesh.points - np.array([1.0, 2.0, 3.0])
    assert np.abs(_sorted(p) - _sorted(-p + 0.0)).max() < 1e-12
    # surface refinement acts on the spherical face only (measured 5 288 tets against 616 at 0.2)
    fine = sphere(R, 0.2, surface_size=0.08, symmetric=True)
    assert fine.n_tets > 4 * sphere(R, 0.2, symmetric=True).n_tets
    for axis in range(3):
        m = fine.points.copy()
        m[:, axis] *= -1.0
        assert np.abs(_sorted(fine.points) - _sorted(m + 0.0)).max() < 1e-12
    with pytest.raises(InputError, match="refine_at"):
        sphere(R, 0.25, refine_at=[(0.0, 0.0, R, 0.05, 0.2)], symmetric=True)


def test_lattice_option_and_cli(tmp_path, capsys):
    from mpfem.cli import main
    from mpfem.mesh.packing_io import read_packing

    pk = lattice_packing("bcc", 1, 0.4, 1.0, 0.2, symmetric=True)
    for particle, centre in zip(pk.particles, ((0.25,) * 3, (0.75,) * 3)):
        p = particle.mesh.points - np.asarray(centre)
        for axis in range(3):
            m = p.copy()
            m[:, axis] *= -1.0
            assert np.abs(_sorted(p) - _sorted(m + 0.0)).max() < 1e-12
    assert "mirror-symmetric" in pk.source
    out = tmp_path / "sc"
    rc = main(["packing", "--lattice", "sc", "--radius", "0.5", "--spacing", "1.0", "--mesh-size", "0.25",
               "--symmetric", "--out", str(out), "--json"])
    assert rc == 0
    assert json.loads(capsys.readouterr().out)["symmetric"] is True
    mesh = read_packing(out).meshes()[0]
    assert mesh.n_tets == sphere(R, 0.25, symmetric=True).n_tets
    assert main(["packing", "--n", "4", "--symmetric", "--out", str(tmp_path / "x")]) == 2
