"""One sphere in the periodic cell and in the wall cell (issue 14): the walls as mirrors.

A frictionless sphere squeezed against its own periodic image stays symmetric about the plane
mid-way between them, which is a rigid frictionless wall: the simple-cubic periodic cell and the
one-sphere wall cell are the same problem. They are the same *discrete* problem only if a wall
meets a surface node with the spring that particle contact gives it against its mirror image:
a wall at twice the contact's penalty scale (mpfem.contact.walls.MIRROR_WALL_SCALE_FACTOR, the
compaction cell's default). At equal scales (the old defaults, 1 and 1) the wall cell was the
softer by one interface compliance, 3.7 % of the final stress at height 0.6 (docs/contact.md
"Walls as mirrors").
"""

import numpy as np
import pytest

from mpfem.compaction.cell import COMPACTION_PENALTY_SCALE, CompactionSpec, CompactionTest
from mpfem.contact.penalty import ParticleContact, _Probe
from mpfem.contact.walls import MIRROR_WALL_SCALE_FACTOR, RigidWall
from mpfem.material import Elastic
from mpfem.mesh.core import TetMesh
from mpfem.mesh.lattice import lattice_packing
from mpfem.mesh.primitives import box
from mpfem.solver.model import PartInput, build_model

#: Closed die to height 0.6 x spacing (issue 14): axial Hencky strain ln(1 / 0.6).
STRAIN_06 = float(np.log(1.0 / 0.6))
MAT = Elastic(E=1300.0, nu=0.35, density=1.48e-9)


def test_a_wall_at_the_mirror_scale_pushes_a_flat_face_as_its_mirror_image_does():
    """A flat face (a Kuhn box, interior nodes of its top face) overlapping its own translated
    copy by d, two-pass particle contact at scale f, against the same face behind a rigid wall
    by d / 2 (the mirror plane) at MIRROR_WALL_SCALE_FACTOR f: every interior node feels the same
    force, to round-off (two kernels, node-to-facet and node-to-plane; the facets of a
    structured face are alike, so the mirror rule is exact there). At equal scales the wall
    pushes half as hard, the old compaction defaults' mismatch."""
    mesh = box((1.0, 1.0, 0.5), (8, 8, 4))
    f, d = COMPACTION_PENALTY_SCALE, 1.0e-3
    image = TetMesh(mesh.points + np.array([0.0, 0.0, 0.5 - d]), mesh.tets)
    pair = build_model([PartInput("a", mesh, MAT, "tet4"), PartInput("b", image, MAT, "tet4")])
    contact = ParticleContact(penalty_scale=f)
    contact.bind(pair)
    state = _Probe(pair.geometry.X)
    contact.apply(pair, state)
    X = pair.geometry.X
    n_a = pair.parts[0].node_stop
    inner = np.flatnonzero((np.abs(X[:n_a, 2] - 0.5) < 1e-12) & np.all((X[:n_a, :2] > 0.2) & (X[:n_a, :2] < 0.8),
                                                                       axis=1))
    assert inner.size == 25
    f_contact = state.force[inner, 2]
    for scale, ratio in ((MIRROR_WALL_SCALE_FACTOR * f, 1.0), (f, 0.5)):
        alone = build_model([PartInput("a", mesh, MAT, "tet4")])
        wall = RigidWall("mirror", (0.0, 0.0, 0.5 - d / 2), (0.0, 0.0, -1.0), penalty_scale=scale)
        wall.bind(alone)
        wstate = _Probe(alone.geometry.X)
        wall.apply(alone, wstate)
        assert f_contact.max() < 0.0
        assert np.allclose(wstate.force[inner, 2], ratio * f_contact, rtol=1e-12, atol=0.0)


def test_wall_springs_count_in_the_increment_before_their_nodes_touch(tmp_path):
    """The walls hand the solver only the springs of the nodes within reach of them: after a
    closed-die run of one sphere to 15 % strain every node that touched a wall (gap <= 0) is
    among them, the nodes round the sphere's equator of each axis are not (they stay ~0.15 mm
    from the wall), and the run keeps its energy balance (what an uncounted spring would break)."""
    packing = lattice_packing("sc", 1, 0.5, 1.0, 0.15)
    spec = CompactionSpec(cell="walls", to_strain=0.15, friction=0.0, history_every=50)
    test = CompactionTest(spec, packing=packing)
    result = test.run()
    walls = [t for t in test._terms if isinstance(t, RigidWall)]
    assert len(walls) == 6
    for wall in walls:
        assert np.all(wall.near[wall.gap <= 0.0]), wall.name
        assert 0 < wall.near.sum() < 0.5 * wall.nodes.size, wall.name
    s = result.summary
    assert s["stopped_by"] == "programme completed"
    # ETOTAL drift over the run's largest energy: 1 %, the suite's bound for contact runs (test_penalty)
    assert abs(s["energy_balance_error"]) < 0.01


def _runs(mesh_size: float, history_every: int) -> dict:
    packing = lattice_packing("sc", 1, 0.5, 1.0, mesh_size)
    out = {}
    for cell in ("periodic", "walls"):
        spec = CompactionSpec(cell=cell, to_strain=STRAIN_06, friction=0.0, history_every=history_every)
        out[cell] = CompactionTest(spec, packing=packing).run()
    return out


def _difference(runs, key: str, start: float) -> float:
    """Largest |key periodic - key walls| over the path from axial strain ``start`` on (at the same
    axial strain), over the wall cell's final value."""
    p, w = runs["periodic"].macro, runs["walls"].macro
    e = np.linspace(start, STRAIN_06 - 0.005, 40)
    diff = np.interp(e, p["E_a"], p[key]) - np.interp(e, w["E_a"], w[key])
    return float(np.max(np.abs(diff)) / w[key][-1])


@pytest.mark.slow
def test_one_sphere_cells_agree_within_2_percent_at_the_shipped_defaults():
    """Issue 14: one frictionless sphere (mesh 0.15 mm), closed die to height 0.6 x spacing, the
    shipped penalty scales (contact 1, walls at the mirror scale 2): the axial Cauchy stress of
    the two cells agrees within 2 % of the wall cell's final value at every strain from 5 % on.
    Measured 0.9-1.2 % (3.7 % with the walls at 1, the periodic cell stiffer and more so as the
    load grows). What is left is ringing along the path (the signed difference changes sign;
    the final stresses agree to 0.03 %) and the meshes: the image meets the sphere's opposite
    cap, not a mirrored copy, and the mirror rule holds for the facets' average. 2 %: the
    issue's figure. The lateral stress, 3x smaller, comes from patches that stay small and
    curved until late, where the mirror rule is not exact (a faceted cap against a faceted cap
    is ~1.6x a cap against a plane at the same overlap, not 2x): measured 3.7 % of its final
    value (periodic lower; 7.4 % with the walls at 1, periodic higher), 1.2 % of the axial one;
    5 % of its own final value."""
    runs = _runs(0.15, 20)
    for cell in runs:
        assert runs[cell].summary["stopped_by"] == "programme completed"
    assert _difference(runs, "Sigma_a", 0.05) < 0.02
    assert _difference(runs, "Sigma_r", 0.05) < 0.05
