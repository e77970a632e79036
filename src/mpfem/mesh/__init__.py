"""Geometry -> tetrahedra. ``TetMesh`` is the format every producer returns.

The pipeline functions load on first use (they bring in gmsh, trimesh, scikit-image)::

    read_packing, write_packing, Packing, default_packing_path   packing files (mesh.packing_io)
    random_packing, mesh_packing                                   generated packings (mesh.packing)
    mesh_surface, mesh_surfaces                                    gmsh tet meshing (mesh.meshing)
    load_stl                                                       STL import and repair (mesh.stl)
    volume_to_surfaces                                             CT volume -> particles (mesh.ct)
"""

from importlib import import_module

from mpfem.mesh.core import TetMesh, boundary_faces, read_mesh, tet_volumes, write_mesh

_LAZY = {
    "read_packing": "packing_io", "write_packing": "packing_io", "Packing": "packing_io",
    "default_packing_path": "packing_io", "default_periodic_packing_path": "packing_io",
    "random_packing": "packing", "mesh_packing": "packing",
    "mesh_surface": "meshing", "mesh_surfaces": "meshing", "load_stl": "stl", "volume_to_surfaces": "ct",
}


def __getattr__(name):
    if name in _LAZY:
        return getattr(import_module(f"mpfem.mesh.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'mpfem.mesh' has no attribute {name!r}")


__all__ = ["TetMesh", "boundary_faces", "read_mesh", "tet_volumes", "write_mesh", *_LAZY]
