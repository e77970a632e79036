"""Helpers of the geometry tests (imported as ``mesh_helpers``: pytest puts this folder on the path)."""

import numpy as np


def icosphere(subdivisions: int, radius: float = 1.0, center=(0.0, 0.0, 0.0)):
    """Icosphere surface (vertices (n, 3), outward faces (k, 3)) of ``radius`` about ``center``."""
    from mpfem.mesh.granule import icosphere as unit

    v, f = unit(subdivisions)
    return v * radius + np.asarray(center, dtype=float), f


def write_stl(path, vertices, faces):
    """Binary STL written by mpfem's own writer (so that the tests control every byte)."""
    from mpfem.mesh.packing_io import _write_stl

    _write_stl(path, np.asarray(vertices, dtype=float), np.asarray(faces))
    return path
