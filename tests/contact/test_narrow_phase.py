"""The narrow phase over the slots that may act (``ParticleContact(narrow_phase="active")``)
against the narrow phase over every slot: the same acting pairs, forces and energies to the
bit at every step, because a skipped slot is one that the clearance bound proves clear of
its part (mpfem.contact._kernels, "Slots that cannot act")."""

import numba
import numpy as np
import pytest

from mpfem.contact import _kernels as CK
from mpfem.contact.penalty import ParticleContact, part_members
from mpfem.errors import InputError
from mpfem.solver.simulation import Simulation

from contact_setups import colliding_spheres

#: The slot buffers that make an acting pair's force and energy (compared bit for bit).
ACTING_BUFFERS = ("p_f", "p_fn", "p_e", "p_d", "p_dw")


class _Shadow:
    """The state fields ParticleContact.apply reads, on the run's x and v, with its own force."""

    def __init__(self, state):
        self.x, self.v, self.dt, self.t, self.step = state.x, state.v, state.dt, state.t, state.step
        self.force = np.zeros_like(state.x)


class _Twin(ParticleContact):
    """Every-slot contact that drives the run, with an active-slots twin applied to the same
    state at every step; mismatches are collected, not raised inside the solver loop."""

    def __init__(self, **options):
        super().__init__(narrow_phase="all", **options)
        self.twin = ParticleContact(narrow_phase="active", **options)
        self.mismatches = []
        self.steps = 0
        self.acting_steps = 0

    def bind(self, model):
        super().bind(model)
        self.twin.bind(model)

    def apply(self, model, state):
        super().apply(model, state)
        self.twin.apply(model, _Shadow(state))
        self.steps += 1
        acting = self.p_tri >= 0
        self.acting_steps += bool(acting.any())
        if not np.array_equal(self.p_tri, self.twin.p_tri):
            self.mismatches.append((state.step, "acting pairs"))
            return
        for name in ACTING_BUFFERS:
            if not np.array_equal(getattr(self, name)[acting], getattr(self.twin, name)[acting]):
                self.mismatches.append((state.step, name))
        if self.energies() != self.twin.energies() or self._pen != self.twin._pen:
            self.mismatches.append((state.step, "energies"))
        if not np.array_equal(self.part_forces(model), self.twin.part_forces(model)):
            self.mismatches.append((state.step, "part forces"))


@pytest.mark.parametrize("friction", [0.0, 0.2])
def test_active_slots_give_every_slots_forces_bit_for_bit(coarse_spheres, friction):
    """Two spheres collide obliquely and separate (4 m/s closing, frictionless and mu = 0.2, so
    the slip history is carried too): at every step the active-slots narrow phase finds the same
    acting pairs with the same forces, energies, deepest penetration and per-part forces, to the
    bit, as the narrow phase over every slot (the reference), while it visits fewer slots."""
    model = colliding_spheres(coarse_spheres)
    term = _Twin(friction=friction)
    Simulation(model, [term], duration=1.4e-5, history_every=50).run()
    assert term.mismatches == []
    assert term.acting_steps > 0.2 * term.steps  # in contact for a fifth of the run at least (30 % measured)
    assert term.summary()["narrow_phase_visits"] == 1.0
    # not vacuous: the twin skipped slots (the share it visited is reported in its summary)
    assert term.twin.summary()["narrow_phase_visits"] < 0.9


def test_active_slots_give_the_same_bits_on_one_and_two_threads(coarse_spheres):
    """The active-slots collision (mu = 0.2) on 1 and 2 threads: the same positions and energies
    to the bit (each slave writes only its own slots; part_motion sums each part in slave order)."""
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs 2 numba threads")
    runs = []
    for threads in (1, 2):
        model = colliding_spheres(coarse_spheres)
        sim = Simulation(model, [ParticleContact(friction=0.2, narrow_phase="active")], duration=6e-6,
                         history_every=10, threads=threads)
        runs.append(sim.run())
    assert np.array_equal(runs[0].state.x, runs[1].state.x)
    assert np.array_equal(runs[0].history["energy"]["ETOTAL"], runs[1].history["energy"]["ETOTAL"])


def test_part_motion_is_the_mean_shift_and_largest_deviation():
    """part_motion against numpy: per part, the mean displacement of its contact nodes since the
    build and the largest distance of a node's displacement from that mean (1e-12 mm: sums of a
    few hundred terms of 0.1 mm; a part without contact nodes: zeros)."""
    rng = np.random.default_rng(3)
    n, s, parts = 400, 300, 4
    x = rng.normal(size=(n, 3))
    slaves = np.sort(rng.choice(n, size=s, replace=False)).astype(np.int64)
    slave_part = rng.integers(0, parts - 1, size=s).astype(np.int64)  # the last part has none
    x_ref = x[slaves] + rng.normal(scale=0.1, size=(s, 3))
    shift, spread = np.full((parts, 3), 7.0), np.full(parts, 7.0)
    CK.part_motion(*part_members(slave_part, parts), slaves, x, x_ref, shift, spread)
    u = x[slaves] - x_ref
    for p in range(parts - 1):
        mine = slave_part == p
        mean = u[mine].mean(axis=0)
        assert np.allclose(shift[p], mean, rtol=0.0, atol=1e-12)
        assert spread[p] == pytest.approx(np.linalg.norm(u[mine] - mean, axis=1).max(), abs=1e-12)
    assert np.all(shift[-1] == 0.0) and spread[-1] == 0.0


def test_bad_narrow_phase_names_the_field():
    with pytest.raises(InputError, match="contact.narrow_phase"):
        ParticleContact(narrow_phase="some")


def test_narrow_phase_reaches_the_term_from_a_scene_and_the_compaction_file():
    """A logic test of the option's path: the term's default and a scene's [contact] without the
    key are "active" (the default since session 6); "all" from a scene and from the compaction
    file ([contact] narrow_phase) reaches the contact term; another value is an InputError naming
    the field."""
    from mpfem.compaction.cell import CompactionSpec, CompactionTest
    from mpfem.compaction.config import parse_config
    from mpfem.scene import _contact

    assert ParticleContact().narrow_phase == "active"
    assert _contact({}, ["a", "b"]).narrow_phase == "active"
    assert _contact({"narrow_phase": "all"}, ["a", "b"]).narrow_phase == "all"
    every = CompactionSpec(**parse_config({"contact": {"narrow_phase": "all"}})["spec"])
    assert _contact(CompactionTest(every).scene_dict()["contact"], ["a"]).narrow_phase == "all"
    with pytest.raises(InputError, match="contact.narrow_phase"):
        _contact({"narrow_phase": "some"}, ["a", "b"])


def test_active_slots_resume_gives_the_same_bits(tmp_path):
    """A periodic run (one sphere pressing on its images, selective mass scaling, the active-slots
    narrow phase) resumed from a checkpoint ends with the same curve and masses, bit for bit, as
    the uninterrupted run: the skip bounds and the parts' motion are carried by the checkpoint."""
    import shutil

    from mpfem.compaction.cell import CompactionSpec, CompactionTest
    from mpfem.mesh.lattice import lattice_packing

    sphere = lattice_packing("sc", 1, 0.5, 1.0, None)
    spec = CompactionSpec(cell="periodic", friction=0.0, history_every=20, contact_mass_scaling=True,
                          to_strain=0.08, checkpoint_every=400, narrow_phase="active")
    first = CompactionTest(spec, out_dir=tmp_path / "a", packing=sphere).run()
    assert first.summary["contact.narrow_phase_visits"] < 1.0
    folder = tmp_path / "b"
    folder.mkdir()
    for name in ("checkpoint.h5", "compaction.json"):
        shutil.copy(tmp_path / "a" / name, folder / name)
    again = CompactionTest(spec, out_dir=folder, packing=sphere).run(resume=True)
    for key in ("Sigma_a", "Sigma_r", "relative_density", "work"):
        assert np.array_equal(again.macro[key], first.macro[key]), key
    assert np.array_equal(again.result.model.masses.mass, first.result.model.masses.mass)


def test_candidate_corners_are_the_candidate_facets_after_builds_and_a_restore(coarse_spheres):
    """The narrow phase reads each candidate's corners from ``BroadPhase.cand_vtx``: after every
    build they are tris[cand_tri] (the numpy gather, another code path), and a term restored
    from a checkpoint, which does not carry them, derives them again."""
    model = colliding_spheres(coarse_spheres)
    sim = Simulation(model, [ParticleContact()], duration=2e-5)
    sim.run()
    term = sim.terms[0]
    bp = term.search
    assert bp.n_builds >= 2 and bp.n_candidates > 0
    assert np.array_equal(bp.cand_vtx, bp.tris[bp.cand_tri])
    saved = term.checkpoint_state()
    assert "cand_vtx" not in saved["search"] and "cand_tri" in saved["search"]
    fresh = ParticleContact()
    fresh.bind(model)
    fresh.restore_state(saved)
    assert np.array_equal(fresh.search.cand_vtx, bp.tris[bp.cand_tri])
