"""The periodic cell (compaction.periodic, contact.periodic): images, invariants, walls agreement."""

import shutil

import numpy as np
import pytest

from mpfem.compaction.cell import CompactionSpec, CompactionTest
from mpfem.contact.penalty import ParticleContact
from mpfem.contact.periodic import PeriodicContact
from mpfem.mesh.lattice import lattice_packing

#: Closed die to height 0.6 x spacing (issue 14): axial Hencky strain ln(1 / 0.6).
STRAIN_06 = float(np.log(1.0 / 0.6))


@pytest.fixture(scope="module")
def sc_packing():
    return lattice_packing("sc", 1, 0.5, 1.0, 0.15)


@pytest.fixture(scope="module")
def bcc_packing():
    return lattice_packing("bcc", 1, 0.43, 1.0, 0.2)


class _State:
    """The fields a contact term's apply reads, at rest."""

    def __init__(self, x):
        self.x = np.ascontiguousarray(x)
        self.v = np.zeros_like(self.x)
        self.force = np.zeros_like(self.x)
        self.t, self.dt, self.step = 0.0, 0.0, 0


def _model(packing):
    from mpfem.scene import Scene

    test = CompactionTest(CompactionSpec(cell="periodic", to_strain=0.1), packing=packing)
    return Scene.from_dict(test.scene_dict()).build_model()


def _affine(model, packing, factor):
    """The reference positions with every particle's centre moved affinely to factor x itself
    (particle shapes kept): the lattice of a cell shrunk by ``factor``."""
    centres = np.array([p.centroid for p in packing.particles])
    return model.geometry.X + (factor - 1.0) * centres[model.topology.node_part]


def _forces(model, x, L):
    term = PeriodicContact(ParticleContact(penalty_scale=1.0),
                           lambda t: (np.asarray(L, float), np.zeros_like(np.asarray(L, float))))
    term.bind(model)
    state = _State(x)
    term.apply(model, state)
    return state.force, term


def test_images_push_and_momentum_is_conserved(bcc_packing):
    """Two bcc spheres (radius 0.43, touching at 0.866 x 0.5 = 0.433) in a cell shrunk to 0.95
    with them: each overlaps its 8 neighbours (one real, seven images). The folded contact forces sum to zero
    (action and reaction both land on real nodes), to round-off against their magnitudes."""
    model = _model(bcc_packing)
    f, term = _forces(model, _affine(model, bcc_packing, 0.95), 0.95 * np.ones(3))
    scale = np.abs(f).sum()
    assert scale > 0 and term.n_active_ghosts > 0
    assert np.abs(f.sum(axis=0)).max() < 1e-12 * scale
    # by the lattice's symmetry the net force on each sphere is zero too (cubic site symmetry),
    # to the mesh's asymmetry: a few % of the one-sided sum
    per_part = np.zeros((2, 3))
    np.add.at(per_part, model.topology.node_part, f)
    assert np.abs(per_part).max() < 0.05 * scale / 2


def test_particle_moved_by_a_period_feels_the_same_forces(bcc_packing):
    """Moving particle 1 by a whole cell edge across a face (or all particles by any vector)
    gives the same physical configuration: every node must feel the same force (no lost
    contact across the faces), to round-off."""
    model = _model(bcc_packing)
    L = 0.95 * np.ones(3)
    x0 = _affine(model, bcc_packing, 0.95)
    f0, _ = _forces(model, x0, L)
    x = x0.copy()
    x[model.topology.node_part == 1] += np.array([L[0], 0.0, -L[2]])
    f1, _ = _forces(model, x, L)
    assert np.allclose(f1, f0, rtol=0, atol=1e-9 * np.abs(f0).max())
    f2, _ = _forces(model, x0 + np.array([0.37, -0.21, 0.55]), L)
    assert np.allclose(f2, f0, rtol=0, atol=1e-9 * np.abs(f0).max())


def test_sheared_cell_particle_moved_by_a_cell_vector_feels_the_same_forces(bcc_packing):
    """A sheared cell, H = (I + Gamma) 0.95 I with engineering shears (0.04, -0.03, 0.05), the
    particles' centres moved with it: moving particle 1 by the cell vectors H e_x - H e_z (a
    whole period, across two faces), or every particle by any vector, gives the same physical
    configuration, so every node feels the same force to round-off; the folded forces sum to zero."""
    from mpfem.compaction.periodic import cell_matrix

    model = _model(bcc_packing)
    H = cell_matrix(0.95 * np.ones(3), [0.04, -0.03, 0.05])
    centres = np.array([p.centroid for p in bcc_packing.particles])
    x0 = model.geometry.X + ((H - np.eye(3)) @ centres.T).T[model.topology.node_part]  # the centres at H c
    f0, term = _forces(model, x0, H)
    scale = np.abs(f0).max()
    assert scale > 0 and term.n_active_ghosts > 0
    assert np.abs(f0.sum(axis=0)).max() < 1e-12 * np.abs(f0).sum()
    x = x0.copy()
    x[model.topology.node_part == 1] += H @ np.array([1.0, 0.0, -1.0])
    f1, _ = _forces(model, x, H)
    assert np.allclose(f1, f0, rtol=0, atol=1e-9 * scale)
    f2, _ = _forces(model, x0 + np.array([0.37, -0.21, 0.55]), H)
    assert np.allclose(f2, f0, rtol=0, atol=1e-9 * scale)


def test_one_sphere_touches_its_own_images(sc_packing):
    """Simple cubic, one sphere (radius 0.5) in a cell shrunk to 0.97 on x only (overlaps 0.03 mm, within the broad-phase reach): it overlaps its
    own images at +x and -x, each once; the forces on its two caps are opposite (sum zero),
    and their resultants point along x (the cell is wide along y, z)."""
    model = _model(sc_packing)
    f, term = _forces(model, model.geometry.X, np.array([0.97, 1.0, 1.0]))
    x = model.geometry.X
    right = f[x[:, 0] > 0.5].sum(axis=0)
    left = f[x[:, 0] < 0.5].sum(axis=0)
    assert right[0] < 0 < left[0]
    assert right[0] == pytest.approx(-left[0], rel=1e-12)
    # the caps' lateral resultants cancel by the sphere's symmetry, to the mesh's asymmetry
    assert np.abs(right[1:]).max() < 0.05 * abs(right[0])


@pytest.fixture(scope="module")
def die_runs(sc_packing):
    """The one-sphere periodic and wall cells, closed die to height 0.6, frictionless, shipped defaults."""
    out = {}
    for cell in ("periodic", "walls"):
        spec = CompactionSpec(cell=cell, to_strain=STRAIN_06, friction=0.0, history_every=20)
        test = CompactionTest(spec, packing=sc_packing)
        out[cell] = (test, test.run())
    return out


def _curve_difference(runs):
    """Largest |Sigma_a periodic - Sigma_a walls| over the path (interpolated at the same axial
    strain, from 5 % strain on), over the wall cell's final axial stress."""
    (_, p), (_, w) = runs["periodic"], runs["walls"]
    e = np.linspace(0.05, STRAIN_06 - 0.005, 40)
    sp = np.interp(e, p.macro["E_a"], p.macro["Sigma_a"])
    sw = np.interp(e, w.macro["E_a"], w.macro["Sigma_a"])
    return float(np.max(np.abs(sp - sw)) / w.macro["Sigma_a"][-1])


def test_one_sphere_periodic_and_wall_cells_agree_at_the_shipped_penalty(die_runs):
    """By symmetry (a frictionless sphere and its image, squeezed), the contact plane stays flat
    mid-way: a rigid frictionless wall, so the simple-cubic periodic cell and the one-sphere
    wall cell carry the same stress. The shipped compaction walls take the mirror scale (twice
    the contact's: a wall meets a node with the spring the node's mirror image gives it,
    docs/contact.md "Walls as mirrors"), so the two cells are one discrete problem up to
    symmetry: measured 1.2 % of the final stress at the worst point (3.9 % before, with walls at
    the contact's scale). 2 %: issue 14's bound, the measured 1.2 % ringing with room."""
    assert _curve_difference(die_runs) < 0.02
    for cell in die_runs:
        s = die_runs[cell][1].summary
        assert s["stopped_by"] == "programme completed"
        assert set(s["curve"][0]) == {"axial_strain", "relative_density", "axial_cauchy", "lateral_cauchy",
                                      "axial_kirchhoff", "lateral_kirchhoff"}


def test_homogenised_stress_equals_the_contact_virial(die_runs):
    """In static equilibrium the volume integral of each particle's stress equals
    sum x (x) f over the forces on its boundary (divergence theorem): the volume average of the
    element stresses (what the cell reports) against the virial of the contact forces (each
    particle's forces at its own nodes, the images' folded back) over the cell volume: two
    independent code paths. The run is
    quasi-static (ALLKE/ALLIE < 5 %); inertia and bulk viscosity make the difference: measured
    0.05 % of the stress norm at height 0.6; 1 % bounds inertia at this loading rate."""
    test, result = die_runs["periodic"]
    state = result.result.state
    contact = next(t for t in test._terms if t.name == "contact")
    vol = float(np.prod(test.cell.lengths(state.t)))
    sigma = test.cell.stress_tensor(state)
    virial = contact.virial() / vol
    assert np.linalg.norm(sigma - virial) < 0.01 * np.linalg.norm(sigma)


def test_restart_gives_the_same_bits(sc_packing, tmp_path):
    """A periodic run resumed from its checkpoint ends with the same history, bit for bit."""
    spec = CompactionSpec(cell="periodic", to_strain=0.08, friction=0.2, history_every=50, checkpoint_every=400)
    first = CompactionTest(spec, out_dir=tmp_path / "a", packing=sc_packing).run()
    folder = tmp_path / "b"
    folder.mkdir()
    for name in ("checkpoint.h5", "compaction.json"):
        shutil.copy(tmp_path / "a" / name, folder / name)
    again = CompactionTest(spec, out_dir=folder, packing=sc_packing).run(resume=True)
    for key in ("Sigma_a", "T_r", "relative_density", "work"):
        assert np.array_equal(again.macro[key], first.macro[key]), key


@pytest.mark.slow
def test_one_sphere_cells_agree_within_2_percent(sc_packing):
    """Issue 14's check: with both penalty scales at 10 (penalty compliance ~1 % of the
    contact's, docs/contact.md) the two cells agree within 2 % of the final stress over the
    closed-die path to height 0.6 x spacing (measured 1.0 %)."""
    runs = {}
    for cell in ("periodic", "walls"):
        spec = CompactionSpec(cell=cell, to_strain=STRAIN_06, friction=0.0, history_every=40,
                              contact_penalty_scale=10.0, wall_penalty_scale=10.0)
        test = CompactionTest(spec, packing=sc_packing)
        runs[cell] = (test, test.run())
    assert _curve_difference(runs) < 0.02


def test_compaction_file_load_unload_reload_on_the_periodic_cell(sc_packing, tmp_path, capsys):
    """`mpfem compact --config` with [cell] kind = "periodic": load, unload to zero axial stress,
    reload; the unloading step reports a springback strain and an unloading modulus."""
    import json

    from mpfem.cli import main
    from mpfem.mesh.packing_io import write_packing

    write_packing(sc_packing, tmp_path / "sc")
    cfg = tmp_path / "lur.toml"
    cfg.write_text(f"""[contact]
friction = 0.0
[cell]
kind = "periodic"
packing = "{tmp_path / 'sc'}"
[output]
history_every = 20
[[step]]
path = "closed-die"
to_strain = 0.15
[[step]]
unload = true
[[step]]
to_strain = 0.18
""")
    assert main(["compact", "--config", str(cfg), "--out", str(tmp_path / "run"), "--quiet", "--json"]) == 0
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["stopped_by"] == "programme completed"
    kinds = [d["kind"] for d in s["programme"]]
    assert kinds == ["load", "unload", "load"]
    assert s["springback_strain"] > 0 and s["unloading_modulus"] > 0
    assert s["wall_penetration_max"] == 0.0


def test_bcc_cell_isostatic_coordination_and_cubic_symmetry(bcc_packing):
    """Two bcc spheres whose surfaces reach across the faces, isostatic to relative density 0.75
    with friction 0.2 (the shipped default): every sphere touches its 8 nearest neighbours (the
    bcc coordination number, all but one of them images), and by the lattice's cubic symmetry the
    axial and lateral stresses are equal; measured 8.59 and 8.48 MPa (1.4 %, the meshes are not
    cubic-symmetric); 4 %."""
    spec = CompactionSpec(cell="periodic", path="iso", to_density=0.75, history_every=100)
    s = CompactionTest(spec, packing=bcc_packing).run().summary
    assert s["stopped_by"] == "programme completed"
    assert s["mean_coordination_final"] == 8.0
    axial, lateral = s["curve"][-1]["axial_cauchy"], s["curve"][-1]["lateral_cauchy"]
    assert axial > 1.0
    assert abs(axial - lateral) < 0.04 * axial


class _EveryImage(PeriodicContact):
    """The periodic contact placing every ghost copy at every increment and testing the
    rebuild on the placed copies (the code path before the nearby-images restriction)."""

    def _select(self, x, allowed):
        super()._select(x, allowed)
        self.active = np.arange(self.ghost_src.size, dtype=np.int64)

    def _moved(self, x_ref, limit2):
        from mpfem.contact.search import max_displacement2

        return max_displacement2(self.inner.search.slaves, self._xs.x, x_ref) > limit2


def test_nearby_images_give_the_bits_of_every_image(bcc_packing, monkeypatch):
    """Only the ghosts in an allowed pair are placed and folded (contact.periodic, cost): a bcc
    closed-die run through several broad-phase rebuilds ends with the same bits as placing all
    26 copies of each particle at every increment (another code path). The rebuild test's
    rounding differs between the two (module docstring): equal bits say it decided alike."""
    spec = CompactionSpec(cell="periodic", path="closed-die", to_strain=0.06, friction=0.2, history_every=100)
    nearby = CompactionTest(spec, packing=bcc_packing).run()
    monkeypatch.setattr("mpfem.contact.periodic.PeriodicContact", _EveryImage)
    every = CompactionTest(spec, packing=bcc_packing).run()
    builds = nearby.summary["contact.broad_phase_builds"]
    assert builds == every.summary["contact.broad_phase_builds"] and builds > 2
    for key in ("Sigma_a", "Sigma_r", "relative_density", "work"):
        assert np.array_equal(nearby.macro[key], every.macro[key]), key


@pytest.mark.slow
def test_one_sphere_pressed_on_its_own_images_keeps_the_energy_balance(sc_packing):
    """One frictionless elastic sphere (gmsh mesh 0.15) in the periodic cell, iso to 8 % in
    3e-3 s at the shipped defaults (the moduli test's loading): it rests on its own images, a
    few loaded nodes on the images' facet edges. Invariant: ETOTAL = ALLKE + ALLIE + ALLVD + ALLCE
    - ALLWK stays at its start (the work of the cell, F : dH, booked by the periodic term),
    within 1 % of the work (the solver's warning level). Measured: 0.08 % with the nodal master
    stiffness (contact.penalty.DEFAULT_MASTER_STIFFNESS); 10 % with the facet rule, whose
    springs jumped at those edges (docs/compaction.md "The moduli probe")."""
    spec = CompactionSpec(cell="periodic", steps=[{"path": "iso", "to_strain": 0.08, "duration": 3e-3}],
                          model="elastic", friction=0.0, history_every=100)
    s = CompactionTest(spec, packing=sc_packing).run().summary
    assert s["stopped_by"] == "programme completed"
    assert s["energy_balance_error"] < 0.01, s["energy_balance_error"]
