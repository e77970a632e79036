"""One sphere in the periodic cell and in the wall cell (issue 14): the walls as mirrors.

A frictionless sphere squeezed against its own periodic image stays symmetric about the plane
mid-way between them, which is a rigid frictionless wall: the simple-cubic periodic cell and the
one-sphere wall cell are the same problem. They are the same *discrete* problem only if a wall
meets a surface node with the spring that particle contact gives it against its mirror image:
a wall at twice the contact's penalty scale (mpfem.contact.walls.MIRROR_WALL_SCALE_FACTOR, the
compaction cell's default). At equal scales (the old defaults, 1 and 1) the wall cell was the
softer by one interface compliance, 3.7 % of the final stress at height 0.6 (docs/contact.md
"Walls as mirrors").

With the gmsh ball the periodic image is a translate of the sphere's mesh, not its mirror; the
mirror-symmetric sphere (mesh.primitives.sphere(symmetric=True)) makes it the mirror. Then the
wall cell keeps the sphere's symmetry to round-off, but the periodic cell does not: the contact of
a vertex pressed on its mirror vertex (the poles) picks one of the tied nearest facets and pushes
along its tilted normal, and the frictionless sphere turns, an instability of the periodic
self-contact (docs/contact.md "Walls as mirrors", "The mirror-symmetric sphere").

In the mesh (docs/contact.md "Convergence in the mesh"): the axial stresses of the two cells agree
within 2 % from mesh 0.15 mm on; the lateral ones only from 0.075 mm (radius / 6.7): at the lattice
packing's default mesh (radius / 4) they differ by 5.6 %, and that difference is mostly the sphere's
turn (it falls to 1.0 % on the symmetric sphere with the periodic rotation held), which falls with
the mesh but not in step with it.
"""

import math

import numpy as np
import pytest

from mpfem.compaction.cell import COMPACTION_PENALTY_SCALE, CompactionSpec, CompactionTest
from mpfem.contact.penalty import DEFAULT_MASTER_STIFFNESS, ParticleContact, _Probe
from mpfem.contact.walls import MIRROR_WALL_SCALE_FACTOR, RigidWall
from mpfem.material import Elastic
from mpfem.mesh.core import TetMesh
from mpfem.mesh.lattice import lattice_packing
from mpfem.mesh.primitives import box, sphere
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


def _runs(mesh_size: float, history_every: int, symmetric: bool = False, cells=("periodic", "walls")) -> dict:
    packing = lattice_packing("sc", 1, 0.5, 1.0, mesh_size, symmetric=symmetric)
    out = {}
    for cell in cells:  # "periodic-held": the periodic cell with the particle's rotation held
        kind = "periodic" if cell.startswith("periodic") else cell
        spec = CompactionSpec(cell=kind, to_strain=STRAIN_06, friction=0.0, history_every=history_every)
        out[cell] = (_HeldRotationTest if cell == "periodic-held" else CompactionTest)(spec, packing=packing).run()
    return out


def _rotation(run) -> float:
    """Rigid rotation (rad) of the particle at the end of a run: the rotation of the polar
    decomposition of the least-squares linear map from the reference to the current node
    positions (about their centres)."""
    X, x = run.result.model.geometry.X, run.result.state.x
    A = np.linalg.lstsq(X - X.mean(axis=0), x - x.mean(axis=0), rcond=None)[0].T
    u, _, vt = np.linalg.svd(A)
    rot = u @ vt
    return float(math.acos(np.clip(0.5 * (np.trace(rot) - 1.0), -1.0, 1.0)))


class _HoldRotation:
    """Holds a body's rigid rotation at zero (for the measurement below, not a shipped term):
    after every other force, nodal forces -m_a alpha x r_a (r_a about the mass centre, m_a the
    solver's lumped masses) with I alpha = T + L / dt, T the torque of the forces and L the
    angular momentum, I the inertia tensor: no net torque or spin is left, and no net force is
    added (sum m_a r_a = 0). Its work is booked as ALLWK."""

    name = "hold_rotation"
    kind = "constraint"

    def bind(self, model) -> None:
        self.m = model.masses.mass
        self._work = 0.0
        self._f = np.zeros_like(model.geometry.X)

    def stable_dt(self, model) -> float:
        return math.inf

    def apply(self, model, state) -> None:
        m, r = self.m, state.x - (self.m[:, None] * state.x).sum(axis=0) / self.m.sum()
        inertia = (m * (r * r).sum(axis=1)).sum() * np.eye(3) - (m[:, None] * r).T @ r
        torque = np.cross(r, state.force).sum(axis=0)
        if state.dt > 0.0:
            torque += np.cross(r, m[:, None] * state.v).sum(axis=0) / state.dt
            self._work += float(np.sum(self._f * state.v)) * state.dt  # the last increment's work
        self._f = -m[:, None] * np.cross(np.linalg.solve(inertia, torque), r)
        state.force += self._f

    def energies(self) -> dict:
        return {"ALLWK": self._work}

    def record(self) -> dict:
        return {}

    def summary(self) -> dict:
        return {}

    def checkpoint_state(self) -> dict:
        return {"work": self._work, "f": self._f}

    def restore_state(self, saved: dict) -> None:
        self._work, self._f = float(saved["work"]), np.asarray(saved["f"])


class _HeldRotationTest(CompactionTest):
    """A compaction test whose particle may not turn (the _HoldRotation term appended)."""

    def _probe_terms(self) -> list:
        return super()._probe_terms() + [_HoldRotation()]


def _difference(runs, key: str, start: float, periodic: str = "periodic") -> float:
    """Largest |key periodic - key walls| over the path from axial strain ``start`` on (at the same
    axial strain), over the wall cell's final value."""
    p, w = runs[periodic].macro, runs["walls"].macro
    e = np.linspace(start, STRAIN_06 - 0.005, 40)
    diff = np.interp(e, p["E_a"], p[key]) - np.interp(e, w["E_a"], w[key])
    return float(np.max(np.abs(diff)) / w[key][-1])


#: The lattice packing's default mesh (lattice_packing's mesh_size None: radius / 4, 0.125 mm here).
DEFAULT_MESH = None
#: A finer mesh (mm, radius / 6.7) for the convergence test: 1 343 nodes, both cells about 20 s CPU
#: (50 s wall on the loaded 2-core machine) against about 8 s at the default mesh.
FINE_MESH = 0.075


@pytest.fixture(scope="module")
def default_mesh_runs():
    """The gmsh ball at the lattice packing's default mesh, closed die to height 0.6, shipped
    defaults, frictionless: the periodic cell and the wall cell."""
    return _runs(DEFAULT_MESH, 20)


def test_one_sphere_cells_agree_axially_within_2_percent_at_the_lattice_default_mesh(default_mesh_runs):
    """Issue 14: one frictionless sphere (gmsh ball at the lattice default mesh, radius / 4),
    closed die to height 0.6 x spacing, the shipped penalty scales (contact 1, walls at the mirror
    scale 2), the periodic cell's nodal master stiffness: the axial Cauchy stress of the two cells
    agrees within 2 % of the wall cell's final value at every strain from 5 % on. 2 %: the
    issue's figure. Measured in the mesh (largest |periodic - walls| from 5 % strain on, % of the
    wall cell's final value; "perturbed": the sphere's nodes moved by 1e-9 R at random, which
    breaks the gmsh ball's exact ties; turn: _rotation at the end; held: the periodic sphere's
    rotation held, _HoldRotation, the wall cell free):

    =========== ===== ======= =================== ================== ============
    mesh (mm)   nodes Sigma_a Sigma_r (perturbed) turn periodic/walls Sigma_r held
    =========== ===== ======= =================== ================== ============
    0.2         118   4.6     7.2                 0.41 / 0.22        -
    0.15        258   0.99    3.0 (2.5)           0.31 / 0.061       1.8
    0.125 dflt  388   0.70    5.6 (6.5)           0.17 / 0.10        2.8
    0.1         661   0.36    2.6 (1.9)           0.11 / 0.035       1.0
    0.075       1343  0.40    0.73 (0.73)         0.049 / 0.012      0.68
    0.06        2561  0.34    0.44                0.029 / 0.0044     -
    =========== ===== ======= =================== ================== ============

    The axial agreement is within 2 % from mesh 0.15 on and falls with the mesh; the lateral one
    is not within 2 % at the default mesh (the xfail below): it is largest at the end of the path
    (periodic lower) and is mostly the sphere's turn, which falls with the mesh but not in step
    (docs/contact.md "Walls as mirrors", "Convergence in the mesh")."""
    runs = default_mesh_runs
    for cell in runs:
        assert runs[cell].summary["stopped_by"] == "programme completed"
    assert _difference(runs, "Sigma_a", 0.05) < 0.02


@pytest.mark.xfail(strict=True, reason="the frictionless sphere turns, 0.17 rad in the periodic cell and 0.10 rad "
                                       "between the walls at the default mesh: lateral stress 5.6 % (6.5 % "
                                       "perturbed; docs/contact.md 'Convergence in the mesh')")
def test_one_sphere_cells_agree_laterally_within_2_percent_at_the_lattice_default_mesh(default_mesh_runs):
    """Issue 14's claim for the lateral Cauchy stress at the same runs as above: within 2 % of the
    wall cell's final value from 5 % strain on. Measured 5.6 % (6.5 % with the sphere's nodes
    moved by 1e-9 R), the periodic cell lower at the end of the path. Mostly the turn, not
    cap-against-cap faceting: on the mirror-symmetric sphere at this mesh, with the periodic
    sphere's rotation held (the wall cell does not turn), the lateral stresses agree to 1.0 %.
    The gmsh ball turns in both cells (0.17 / 0.10 rad); holding the periodic one alone leaves
    2.8 %, holding both 2.1 % (its image meets a differently faceted cap). Tolerance 2 %, the
    issue's."""
    assert _difference(default_mesh_runs, "Sigma_r", 0.05) < 0.02


@pytest.mark.slow
def test_one_sphere_cells_agree_within_2_percent_on_a_finer_mesh(default_mesh_runs):
    """The walls-vs-periodic difference is a discretisation error and falls with the mesh: the
    same runs at mesh 0.075 mm (radius / 6.7): axial and lateral Cauchy stress within 2 % of the
    wall cell's final value from 5 % strain on (measured 0.40 % and 0.73 %, the same with the
    nodes moved by 1e-9 R; 0.34 % / 0.44 % at 0.06), and the periodic sphere turns less than at
    the default mesh (measured 0.049 against 0.17 rad; the symmetric problem has no rotation,
    so the turn is an error of the discretisation too). 2 %: the issue's figure."""
    runs = _runs(FINE_MESH, 20)
    for cell in runs:
        assert runs[cell].summary["stopped_by"] == "programme completed"
    assert _difference(runs, "Sigma_a", 0.05) < 0.02
    assert _difference(runs, "Sigma_r", 0.05) < 0.02
    assert _rotation(runs["periodic"]) < _rotation(default_mesh_runs["periodic"])


@pytest.mark.xfail(strict=True, reason="the nearest-facet rule picks one of the tied facets at a vertex: "
                                       "measured 13 % of the normal force sideways (docs/contact.md)")
def test_a_pole_pressed_on_its_mirror_pole_is_pushed_along_the_mirror_normal():
    """The mirror-symmetric sphere (mesh 0.15 mm) against its periodic image along z at overlap
    0.01 mm, which is its mirror image across z = R - d/2: the configuration is invariant under
    x -> -x and y -> -y about the sphere's axis, so the net contact force on the sphere has no x
    or y component (symmetry) and no torque. The two-pass contact of the periodic cell (its
    nodal master stiffness) breaks it: the pole node lies inside the image's pole, equally far
    from the facets around it, and the nearest-facet rule (ties to the lower index) pushes it
    along one tilted facet normal; the reaction of the other pass lands on another facet:
    measured 0.59 N sideways of 4.50 N (13 %), 0.29 N mm of torque (0.73 of 5.56 N with the
    facet rule: the direction is the nearest facet's either way). The same probe along y gives
    3.6 %, along x none, and at mesh 0.125 none on any axis (1e-3 of F R of torque), where the
    free periodic sphere still turns 0.19 rad: a seed of the turn, not its cause (docs/contact.md).
    1e-9: round-off of the summed forces, the symmetric case's expectation."""
    R, d = 0.5, 0.01
    mesh = sphere(R, 0.15, symmetric=True)
    image = TetMesh(mesh.points + np.array([0.0, 0.0, 2.0 * R - d]), mesh.tets)
    mirrored = mesh.points * np.array([1.0, 1.0, -1.0]) + np.array([0.0, 0.0, 2.0 * R - d])
    assert np.abs(np.sort(image.points, axis=0) - np.sort(mirrored, axis=0)).max() < 1e-12  # image = mirror
    pair = build_model([PartInput("a", mesh, MAT, "tet4"), PartInput("b", image, MAT, "tet4")])
    contact = ParticleContact(penalty_scale=COMPACTION_PENALTY_SCALE, master_stiffness=DEFAULT_MASTER_STIFFNESS)
    contact.bind(pair)
    state = _Probe(pair.geometry.X)
    contact.apply(pair, state)
    n = pair.parts[0].node_stop
    force = state.force[:n].sum(axis=0)
    torque = np.cross(pair.geometry.X[:n], state.force[:n]).sum(axis=0)
    assert force[2] < 0.0
    assert np.abs(force[:2]).max() < 1e-9 * abs(force[2])
    assert np.abs(torque).max() < 1e-9 * abs(force[2]) * R


@pytest.fixture(scope="module")
def symmetric_runs():
    """The mirror-symmetric sphere at the lattice default mesh (radius / 4), closed die to height
    0.6, shipped defaults: the wall cell, the periodic cell, and the periodic cell with the
    sphere's rotation held."""
    return _runs(DEFAULT_MESH, 20, symmetric=True, cells=("walls", "periodic", "periodic-held"))


@pytest.mark.slow
def test_symmetric_sphere_cells_agree_within_2_percent_when_the_sphere_does_not_turn(symmetric_runs):
    """Issue 14 with the mirror-symmetric sphere: the wall cell keeps the sphere's mirror symmetry
    by itself (rotation measured 2e-8 rad: the walls push along their normals), and so does the
    periodic cell when its rigid rotation is held (_HoldRotation; symmetry forbids the rotation,
    but the periodic self-contact is unstable to it). Then the axial and the lateral Cauchy
    stress of the two cells agree within 2 % of the wall cell's final value at every strain from
    5 % on: measured 0.40 % (Σ_a) and 1.02 % (Σ_r) at the default mesh; 0.24 / 0.86 % at mesh
    0.15, 0.57 / 0.66 % at 0.1. What is left is the wall against the two-pass contact on facets
    (docs/contact.md: per face 0.74-1.03 of the wall's force along the path) and ringing. 2 %:
    the issue's figure. Rotations: the wall cell's 1e-6 rad (round-off; measured 2e-8), the held
    periodic cell's 5e-3 rad (measured 3.7e-4; the free one turns 0.19 rad). Energy balance,
    every cell (ETOTAL drift over the run's largest energy, 1 %, the suite's bound for contact
    runs): measured 5e-7 (walls), 5e-5 (periodic), 1.1e-5 (held; the hold's power -alpha . L
    vanishes with L)."""
    runs = symmetric_runs
    for cell in runs:
        assert runs[cell].summary["stopped_by"] == "programme completed"
        assert abs(runs[cell].summary["energy_balance_error"]) < 0.01
    assert _rotation(runs["walls"]) < 1e-6
    assert _rotation(runs["periodic-held"]) < 5e-3
    assert _difference(runs, "Sigma_a", 0.05, "periodic-held") < 0.02
    assert _difference(runs, "Sigma_r", 0.05, "periodic-held") < 0.02


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="the periodic cell's sphere turns (0.19 rad by height 0.6): lateral stress "
                                       "4.3 %, axial 0.85 % (docs/contact.md)")
def test_symmetric_sphere_cells_agree_within_2_percent_at_the_shipped_defaults(symmetric_runs):
    """Issue 14's claim with the mirror-symmetric sphere at the default mesh and nothing held: the
    periodic cell's frictionless sphere turns (0.19 rad at the end) while the wall cell's does
    not, and the cells then differ by 0.85 % (Σ_a) and 4.3 % (Σ_r, 3.7 % with the nodes moved by
    1e-9 R) of the final values. In the mesh (Σ_a / Σ_r, turn): 0.2 mm 4.3 / 14.1 %, 0.20 rad;
    0.15 mm 1.6 / 4.2 %, 0.25 rad; 0.1 mm 0.40 / 3.8 %, 0.065 rad; 0.075 mm 0.37 / 1.3 %,
    0.056 rad. Tolerance 2 %, the issue's."""
    runs = symmetric_runs
    assert _difference(runs, "Sigma_a", 0.05) < 0.02
    assert _difference(runs, "Sigma_r", 0.05) < 0.02
