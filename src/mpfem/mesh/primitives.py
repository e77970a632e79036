"""Meshes of simple shapes: structured boxes (no mesher needed) and gmsh spheres."""

from __future__ import annotations

import contextlib
import itertools

import numpy as np

from mpfem.errors import InputError
from mpfem.mesh.core import TetMesh, oriented

# Kuhn (Freudenthal) split of the unit cube into six tets along the main diagonal 0-7; the cube's
# corners are numbered i + 2 j + 4 k. Neighbouring cubes share conforming face diagonals.
_KUHN = np.array([[0, 1, 3, 7], [0, 3, 2, 7], [0, 2, 6, 7], [0, 6, 4, 7], [0, 4, 5, 7], [0, 5, 1, 7]])
#: A symmetric sphere's octant node within this fraction of the radius of a coordinate plane lies
#: on it (gmsh places the plane faces' nodes on them to round-off, ~1e-16 of the radius).
_PLANE_TOLERANCE = 1.0e-9


def box(lengths, divisions, origin=(0.0, 0.0, 0.0)) -> TetMesh:
    """A box [origin, origin + lengths] (mm) of nx*ny*nz cubes, each split into six tets."""
    lengths = np.asarray(lengths, dtype=np.float64)
    nx, ny, nz = (int(n) for n in divisions)
    if min(nx, ny, nz) < 1 or np.any(lengths <= 0):
        raise InputError("box", "lengths must be positive and divisions at least 1")
    axes = [np.linspace(0.0, L, n + 1) for L, n in zip(lengths, (nx, ny, nz))]
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    points = np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()]) + np.asarray(origin, dtype=np.float64)

    def nid(i, j, k):
        return (i * (ny + 1) + j) * (nz + 1) + k

    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    i, j, k = i.ravel(), j.ravel(), k.ravel()
    corners = np.stack([nid(i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1)) for c in range(8)], axis=1)
    tets = corners[:, _KUHN].reshape(-1, 4)
    return TetMesh(points, oriented(points, tets)).checked("box")


def sphere(radius: float, size: float, center=(0.0, 0.0, 0.0), surface_size: float | None = None,
           refine_at=(), symmetric: bool = False) -> TetMesh:
    """A tetrahedral ball of ``radius`` (mm) meshed by gmsh with target edge ``size`` (mm).

    ``surface_size`` (optional) refines the mesh near the whole surface, where contact happens.
    ``refine_at``: rows of (x, y, z, local size, radius of influence), points relative to the
    centre (mm): the size grows linearly from the local size at the point to ``size`` at the
    radius of influence (e.g. the poles of a sphere squeezed between two platens).
    ``symmetric``: mesh one octant (x, y, z >= 0 about the centre) and reflect it across the three
    coordinate planes (``mirror_octant``): the mesh is its own mirror image in each plane through
    the centre, so a sphere's image across a face of a periodic cell is its mirror. Not with
    ``refine_at`` (the points would need mirroring too).
    """
    if radius <= 0 or size <= 0:
        raise InputError("sphere", "radius and mesh_size must be positive")
    if size > radius:
        raise InputError("mesh_size", f"{size} mm is larger than the sphere radius {radius} mm",
                         "use a mesh_size of at most radius / 4")
    if symmetric and len(refine_at):
        raise InputError("sphere", "refine_at is not mirrored by symmetric=True",
                         "refine the whole surface (surface_size) or drop symmetric")
    import gmsh

    with gmsh_session("sphere"):
        ball = gmsh.model.occ.addSphere(0.0, 0.0, 0.0, radius)
        if symmetric:
            # the octant: the ball cut by a cube of twice its radius from the centre
            octant = gmsh.model.occ.addBox(0.0, 0.0, 0.0, 2.0 * radius, 2.0 * radius, 2.0 * radius)
            gmsh.model.occ.intersect([(3, ball)], [(3, octant)])
        gmsh.model.occ.synchronize()
        local = [float(r[3]) for r in refine_at]
        gmsh.option.setNumber("Mesh.MeshSizeMin", min([size, surface_size or size, *local]))
        gmsh.option.setNumber("Mesh.MeshSizeMax", size)
        gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
        gmsh.option.setNumber("Mesh.Algorithm3D", 1)
        gmsh.option.setNumber("Mesh.Optimize", 1)
        gmsh.option.setNumber("General.NumThreads", 1)
        fields = []
        for k, (px, py, pz, h, r_infl) in enumerate(refine_at):
            point = gmsh.model.occ.addPoint(px, py, pz)
            gmsh.model.occ.synchronize()
            fields.append(distance_threshold_field("PointsList", [point], h, size, 0.0, r_infl))
        if surface_size is not None:
            surfaces = [tag for _, tag in gmsh.model.getEntities(2)
                        if not symmetric or min(gmsh.model.occ.getCenterOfMass(2, tag)) > _PLANE_TOLERANCE * radius]
            fields.append(distance_threshold_field("SurfacesList", surfaces, surface_size, size, 0.0, 0.5 * radius))
        if fields:
            fmin = gmsh.model.mesh.field.add("Min")
            gmsh.model.mesh.field.setNumbers(fmin, "FieldsList", fields)
            gmsh.model.mesh.field.setAsBackgroundMesh(fmin)
        points, tets = gmsh_tetrahedra()
    tets = oriented(points, tets)
    if symmetric:
        points, tets = mirror_octant(points, tets, _PLANE_TOLERANCE * radius)
    points = points + np.asarray(center, dtype=np.float64)
    return TetMesh(points, tets).checked("sphere")


def mirror_octant(points: np.ndarray, tets: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """The 8 reflections of a tet mesh of the octant x, y, z >= 0 (mm) across the coordinate planes.

    Coordinates within ``tolerance`` (mm) of a plane are set to 0 on it first, so the nodes that
    each plane's face shares with its reflection coincide exactly and are merged: the result is
    conformal (each plane's face was meshed once) and its node set is its own reflection in each
    plane to the last bit. A reflection with an odd number of sign flips reverses a tet's
    orientation; it is restored by swapping its last two nodes. Returns (points, tets), the
    octant's nodes first, positively oriented tets in the octants' order (+ + +, + + -, ...).
    """
    points = np.where(np.abs(points) <= tolerance, 0.0, points)
    if points.min() < 0.0:
        raise InputError("sphere", f"an octant node lies at {points.min():.3g} mm, outside x, y, z >= 0")
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=3)))
    copies, cells = [], []
    for k, s in enumerate(signs):
        copies.append(points * s + 0.0)  # + 0.0: -0.0 on a plane becomes 0.0
        t = tets + k * points.shape[0]
        cells.append(t[:, [0, 1, 3, 2]] if np.prod(s) < 0 else t)
    stacked = np.concatenate(copies)
    # first occurrence of each distinct node, in the order of appearance (the octant's first)
    _, first, inverse = np.unique(stacked, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return stacked[first[order]], rank[inverse.ravel()][np.concatenate(cells)]


def annulus_sector(inner: float, outer: float, height: float, size: float, angle_deg: float = 90.0) -> TetMesh:
    """A thick-walled cylinder sector inner <= r <= outer, 0 <= z <= height, 0 <= theta <= angle
    (mm, degrees), meshed by gmsh with target edge ``size``. With angle 90 and frictionless
    walls on x = 0 and y = 0 it is a quarter of a full cylinder by symmetry."""
    if not 0 < inner < outer or height <= 0 or size <= 0:
        raise InputError("annulus", "needs 0 < inner < outer, height > 0 and size > 0")
    import math

    import gmsh

    with gmsh_session("annulus"):
        a = math.radians(angle_deg)
        outer_tag = gmsh.model.occ.addCylinder(0, 0, 0, 0, 0, height, outer, angle=a)
        inner_tag = gmsh.model.occ.addCylinder(0, 0, 0, 0, 0, height, inner, angle=a)
        gmsh.model.occ.cut([(3, outer_tag)], [(3, inner_tag)])
        gmsh.model.occ.synchronize()
        points, tets = _uniform_tetrahedra(size)
    return TetMesh(points, oriented(points, tets)).checked("annulus")


@contextlib.contextmanager
def gmsh_session(model: str):
    """A silent gmsh model named ``model``; gmsh is initialised here (and finalised after) unless
    the caller already holds a session."""
    import gmsh

    initialized_here = not gmsh.isInitialized()
    if initialized_here:
        gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add(model)
        yield
    finally:
        if initialized_here:
            gmsh.finalize()


def distance_threshold_field(entities: str, tags, size_min: float, size_max: float, dist_min: float,
                             dist_max: float) -> int:
    """A gmsh size field (its tag): ``size_min`` (mm) within ``dist_min`` of the ``entities``
    ("PointsList", "SurfacesList", ...) ``tags``, growing linearly to ``size_max`` at ``dist_max``."""
    import gmsh

    fd = gmsh.model.mesh.field.add("Distance")
    gmsh.model.mesh.field.setNumbers(fd, entities, tags)
    ft = gmsh.model.mesh.field.add("Threshold")
    gmsh.model.mesh.field.setNumber(ft, "InField", fd)
    gmsh.model.mesh.field.setNumber(ft, "SizeMin", size_min)
    gmsh.model.mesh.field.setNumber(ft, "SizeMax", size_max)
    gmsh.model.mesh.field.setNumber(ft, "DistMin", dist_min)
    gmsh.model.mesh.field.setNumber(ft, "DistMax", dist_max)
    return ft


def gmsh_tetrahedra():
    """Mesh the current gmsh model in 3-D; return (points (n, 3) mm, tets (m, 4) indexing points,
    as gmsh orients them), and remove the model. The one place that reads gmsh's tetrahedra."""
    import gmsh

    gmsh.model.mesh.generate(3)
    node_tags, coords, _ = gmsh.model.mesh.getNodes()
    _, elem_nodes = gmsh.model.mesh.getElementsByType(4)
    gmsh.model.remove()
    index = np.empty(int(node_tags.max()) + 1, dtype=np.int64)
    index[node_tags.astype(np.int64)] = np.arange(node_tags.size)
    return coords.reshape(-1, 3), index[elem_nodes.astype(np.int64).reshape(-1, 4)]


def _uniform_tetrahedra(size: float):
    """gmsh_tetrahedra of the current model at one target edge ``size`` (mm) everywhere, serial."""
    import gmsh

    gmsh.option.setNumber("Mesh.MeshSizeMin", size)
    gmsh.option.setNumber("Mesh.MeshSizeMax", size)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("General.NumThreads", 1)
    return gmsh_tetrahedra()


def solid_cylinder(radius: float, height: float, size: float, center=(0.0, 0.0)) -> TetMesh:
    """A full cylinder r <= radius about the axis through ``center`` (x, y) along z,
    0 <= z <= height (mm), meshed by gmsh with target edge ``size``: a solid slug for a die."""
    if radius <= 0 or height <= 0 or size <= 0:
        raise InputError("cylinder", "needs radius > 0, height > 0 and size > 0")
    import gmsh

    with gmsh_session("cylinder"):
        gmsh.model.occ.addCylinder(center[0], center[1], 0, 0, 0, height, radius)
        gmsh.model.occ.synchronize()
        points, tets = _uniform_tetrahedra(size)
    return TetMesh(points, oriented(points, tets)).checked("cylinder")
