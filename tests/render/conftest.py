"""One small compaction run shared by the picture and per-particle tests: eight spheres in a
simple cubic 2x2x2 arrangement, gaps of 1 % of the radius between them and to the walls, closed
die to 20 % axial strain (firm lateral contacts: at 15 % they open and shut with the dynamic
noise at the last rows), frictionless (about 7 s)."""

import numpy as np
import pytest

#: Sphere radius (mm), mesh size (mm) and the gap between neighbours as a fraction of the radius.
RADIUS = 0.25
MESH_SIZE = RADIUS / 3.0
GAP = 0.01
AXIAL_STRAIN = 0.2


def cubic_cluster(nx: int, ny: int, nz: int):
    """nx x ny x nz spheres on a simple cubic lattice of spacing 2 R (1 + GAP), in a box that
    leaves the same gap to the walls: a packing with known neighbours."""
    from mpfem.mesh.packing_io import Packing, Particle
    from mpfem.mesh.primitives import sphere

    base = sphere(RADIUS, MESH_SIZE)
    spacing = 2.0 * RADIUS * (1.0 + GAP)
    particles = [Particle.from_mesh(k, base.translated((np.array(ijk) + 0.5) * spacing))
                 for k, ijk in enumerate(np.ndindex(nx, ny, nz))]
    return Packing(np.zeros(3), np.array([nx, ny, nz]) * spacing, particles)


@pytest.fixture(scope="session")
def cluster_run(tmp_path_factory):
    """(folder, CompactionResult, CompactionTest) of the 2x2x2 cluster pressed to AXIAL_STRAIN in
    a closed die."""
    from mpfem.compaction import CompactionSpec, CompactionTest

    folder = tmp_path_factory.mktemp("cluster")
    spec = CompactionSpec(path="closed-die", to_strain=AXIAL_STRAIN, friction=0.0, history_every=50)
    test = CompactionTest(spec, out_dir=folder, packing=cubic_cluster(2, 2, 2))
    return folder, test.run(), test
