"""Shared fixtures of the geometry tests: small analytic bodies, written as STL where needed."""

import numpy as np
import pytest


def icosphere(subdivisions: int, radius: float = 1.0, center=(0.0, 0.0, 0.0)):
    from mpfem.mesh.granule import icosphere as unit

    v, f = unit(subdivisions)
    return v * radius + np.asarray(center, dtype=float), f


def write_stl(path, vertices, faces):
    """Binary STL written by hand (so that the tests control every byte)."""
    from mpfem.mesh.packing_io import _write_stl

    _write_stl(path, np.asarray(vertices, dtype=float), np.asarray(faces))
    return path


@pytest.fixture
def sphere_stl(tmp_path):
    v, f = icosphere(3, 0.45)
    return write_stl(tmp_path / "sphere.stl", v, f)
