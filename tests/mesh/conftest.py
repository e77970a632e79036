"""Shared fixtures of the geometry tests."""

import pytest
from mesh_helpers import icosphere, write_stl


@pytest.fixture
def sphere_stl(tmp_path):
    """A 1280-triangle sphere of radius 0.45 mm as a binary STL."""
    v, f = icosphere(3, 0.45)
    return write_stl(tmp_path / "sphere.stl", v, f)
