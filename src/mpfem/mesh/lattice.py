"""Lattice packings of equal spheres, for verification in a periodic cell.

A cubic lattice of N^3 unit cells of side A (mm) holds its spheres (radius R, mm) at the sites
of the unit cell's basis, in fractions of A::

    sc   (0, 0, 0)                                           1 sphere per unit cell
    bcc  (0, 0, 0), (1/2, 1/2, 1/2)                          2
    fcc  (0, 0, 0), (1/2, 1/2, 0), (1/2, 0, 1/2), (0, 1/2, 1/2)   4

shifted by SITE_OFFSET so that no centre lies on a face of the box: the simple-cubic spheres
sit in the middle of their unit cells (a one-sphere sc packing is also a wall cell), the bcc and
fcc sites a quarter spacing in. The packing's box is
the periodic cell [0, N A]^3: the spheres that reach across a face meet their neighbours'
images there. Spheres touch when R equals the contact radius of the lattice: A / 2 (sc),
sqrt(3) A / 4 (bcc), sqrt(2) A / 4 (fcc); a larger radius overlaps and is refused. The relative
density is (sites per unit cell) (4/3) pi R^3 / A^3 of the tet meshes' volume (a little below
the sphere's: the facets cut the surface).
"""

from __future__ import annotations

import numpy as np

from mpfem.errors import InputError

#: Sites of the unit cell, in fractions of the spacing.
BASIS = {
    "sc": ((0.0, 0.0, 0.0),),
    "bcc": ((0.0, 0.0, 0.0), (0.5, 0.5, 0.5)),
    "fcc": ((0.0, 0.0, 0.0), (0.5, 0.5, 0.0), (0.5, 0.0, 0.5), (0.0, 0.5, 0.5)),
}
#: Nearest-neighbour distance of each lattice over the spacing: spheres touch at R = half of it.
NEIGHBOUR_DISTANCE = {"sc": 1.0, "bcc": float(np.sqrt(3.0) / 2.0), "fcc": float(np.sqrt(2.0) / 2.0)}
#: Offset of the lattice in the box, in fractions of the spacing: no centre on a face.
SITE_OFFSET = {"sc": 0.5, "bcc": 0.25, "fcc": 0.25}


def lattice_centres(kind: str, cells: int, spacing: float) -> np.ndarray:
    """(N^3 sites, 3) sphere centres (mm) of ``cells``^3 unit cells of side ``spacing``."""
    if kind not in BASIS:
        raise InputError("--lattice", f"unknown lattice {kind!r}", f"use one of {sorted(BASIS)}")
    if cells < 1:
        raise InputError("--cells", f"must be at least 1, got {cells}")
    if not spacing > 0:
        raise InputError("--spacing", f"must be > 0 (mm), got {spacing}")
    i, j, k = np.meshgrid(*(np.arange(cells),) * 3, indexing="ij")
    corners = np.column_stack([i.ravel(), j.ravel(), k.ravel()]).astype(np.float64)
    basis = np.asarray(BASIS[kind])
    sites = (corners[:, None, :] + basis[None, :, :]).reshape(-1, 3)
    return (sites + SITE_OFFSET[kind]) * spacing


def lattice_packing(kind: str, cells: int, radius: float, spacing: float, mesh_size: float | None = None,
                    symmetric: bool = False):
    """A ``Packing`` of gmsh-meshed spheres on a lattice (module docstring); box = the periodic
    cell. ``mesh_size`` (mm): the spheres' element edge (default radius / 4). One sphere is
    meshed and translated to every site, so all spheres have the same mesh. ``symmetric``: that
    sphere is meshed in one octant and mirrored across its three coordinate planes
    (``primitives.sphere(symmetric=True)``), so the mesh is its own mirror image in every plane
    through its centre parallel to a face of the cell: a sphere's periodic image across a face
    (a translate) is then also its mirror image across the plane mid-way."""
    from mpfem.mesh.packing_io import Packing, Particle
    from mpfem.mesh.primitives import sphere

    centres = lattice_centres(kind, cells, spacing)
    if not radius > 0:
        raise InputError("--radius", f"must be > 0 (mm), got {radius}")
    touch = 0.5 * NEIGHBOUR_DISTANCE[kind] * spacing
    if radius > touch * (1.0 + 1e-12):
        raise InputError("--radius", f"{radius} mm overlaps the neighbours of the {kind} lattice of spacing "
                                     f"{spacing} mm", f"use at most {touch:.6g} mm (spheres touching)")
    size = mesh_size if mesh_size is not None else 0.25 * radius
    ball = sphere(radius, size, symmetric=symmetric)
    particles = [Particle.from_mesh(k, ball.translated(c)) for k, c in enumerate(centres)]
    L = cells * spacing
    mirrored = ", mirror-symmetric" if symmetric else ""
    return Packing(np.zeros(3), np.full(3, L), particles,
                   source=f"{kind} lattice, {cells}^3 unit cells of {spacing} mm, spheres of {radius} mm, "
                          f"mesh size {size} mm{mirrored} (mpfem packing --lattice)", periodic=True)
