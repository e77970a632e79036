"""Fixtures of the contact tests."""

import pytest

from contact_setups import RADIUS
from mpfem.mesh.primitives import sphere


@pytest.fixture(scope="session")
def coarse_spheres():
    """Two coarse gmsh balls (R = 0.45 mm, size 0.15 mm), 0.02 mm apart along z."""
    return (sphere(RADIUS, 0.15, center=(0.0, 0.0, -RADIUS - 0.01)),
            sphere(RADIUS, 0.15, center=(0.03, 0.02, RADIUS + 0.01)))

