"""Geometry -> tetrahedra. ``TetMesh`` is the format every producer returns."""

from mpfem.mesh.core import TetMesh, boundary_faces, read_mesh, tet_volumes, write_mesh

__all__ = ["TetMesh", "boundary_faces", "read_mesh", "tet_volumes", "write_mesh"]
