"""Contact-aware selective mass scaling on the periodic cell (solver.contact_mass with
contact.periodic, issue 15).

The periodic contact hands the solver its springs' row sums with every ghost node's row folded
onto its source node (``PeriodicContact.penalty_springs``): a ghost moves with its source and
carries its mass, so the mass the selective term adds to a real node is the mass of all its
images too, and a node that touches its own image counts both ends of that spring. The cell's
macroscopic drive moves only the images (x_g = x_src + H o), which no node's mass enters.

One frictionless sphere (the gmsh ball at the lattice packing's default mesh, radius / 4), closed
die to height 0.6 x spacing at the shipped defaults (the set-up of
tests/compaction/test_periodic_wall_agreement.py), ``contact_mass_scaling`` on:

- invariants: the run takes its target increment at every step, the elements set it and the
  springs, with the added masses, allow at least the target; the total momentum (nothing but
  the sphere and its images: zero) stays zero to round-off while the masses grow; masses only
  grow, and only on surface nodes; ETOTAL (the accretion's kinetic-energy loss booked as ALLWK)
  stays at its start;
- another code path: the wall cell with selective mass scaling, the sphere's mirror problem,
  agrees as closely as the two cells do without it;
- a resumed run has the same bits (the masses travel in the checkpoint).
"""

import math
import shutil

import numpy as np
import pytest

from mpfem.compaction.cell import CompactionSpec, CompactionTest
from mpfem.mesh.lattice import lattice_packing

#: Closed die to height 0.6 x spacing (issue 14's set-up): axial Hencky strain ln(1 / 0.6).
STRAIN_06 = float(np.log(1.0 / 0.6))


class _MomentumProbe:
    """Records at every step (before the selective term adds its mass) the largest component of
    the total momentum sum_a m_a v_a and of sum_a |m_a v_a| (t mm/s) on the half-step velocities
    with their masses, and counts the steps in which some node's mass fell (test-only term)."""

    name = "momentum_probe"
    kind = "observer"

    def bind(self, model) -> None:
        self.mass = model.masses.mass  # the selective term's masses (updated in place)
        self.previous = self.mass.copy()
        self.momentum, self.scale, self.lighter_steps = [], [], 0

    def stable_dt(self, model) -> float:
        return math.inf

    def apply(self, model, state) -> None:
        mv = self.mass[:, None] * state.v
        self.momentum.append(float(np.abs(mv.sum(axis=0)).max()))
        self.scale.append(float(np.abs(mv).sum(axis=0).max()))
        self.lighter_steps += int(np.any(self.mass < self.previous))
        self.previous[:] = self.mass

    def energies(self) -> dict:
        return {}

    def record(self) -> dict:
        return {}

    def summary(self) -> dict:
        return {}

    def checkpoint_state(self) -> dict:
        return {}

    def restore_state(self, saved: dict) -> None:
        pass


class _ProbedTest(CompactionTest):
    """A compaction test with the momentum probe appended to its terms."""

    def _probe_terms(self) -> list:
        self.probe = _MomentumProbe()
        return super()._probe_terms() + [self.probe]


def _spec(cell: str, selective: bool = True, **kw) -> CompactionSpec:
    kw.setdefault("to_strain", STRAIN_06)
    return CompactionSpec(cell=cell, friction=0.0, history_every=20, contact_mass_scaling=selective, **kw)


@pytest.fixture(scope="module")
def one_sphere():
    return lattice_packing("sc", 1, 0.5, 1.0, None)


@pytest.fixture(scope="module")
def selective_runs(one_sphere):
    """The periodic cell (with the momentum probe) and the wall cell, selective mass scaling on."""
    periodic = _ProbedTest(_spec("periodic"), packing=one_sphere)
    return {"periodic": (periodic, periodic.run()),
            "walls": (None, CompactionTest(_spec("walls"), packing=one_sphere).run())}


def _axial_difference(run, reference, key: str = "Sigma_a", start: float = 0.05) -> float:
    """Largest |run - reference| of ``key`` at equal axial strain from ``start`` on, over the
    reference's final value (the measure of test_periodic_wall_agreement)."""
    strain = np.linspace(start, STRAIN_06 - 0.005, 40)
    a, b = run.macro, reference.macro
    gap = np.interp(strain, a["E_a"], a[key]) - np.interp(strain, b["E_a"], b[key])
    return float(np.max(np.abs(gap)) / b[key][-1])


def test_periodic_selective_run_takes_its_target_increment(selective_runs):
    """Every increment is the mass-scaling target (to round-off; the last is clipped to the end
    time), the elements limit it, and the springs' own bound with the added masses is at least
    target / dt_safety (the selective rule sizes the masses to that bound, so dt_safety x bound
    = target): the springs never set the increment. Without selective mass scaling the same
    run is limited by the periodic contact's springs (6 783 steps, dt 1.06e-7 s; 3 832 with)."""
    test, result = selective_runs["periodic"]
    s = result.summary
    term = next(t for t in test._terms if t.name == "contact_mass")
    target = term.target_dt
    assert s["increment_limited_by"] == "elements"
    assert s["dt_min"] == pytest.approx(target, rel=1e-12)
    dt = np.asarray(result.result.history["dt"])[:-1]
    np.testing.assert_allclose(dt, target, rtol=1e-12)
    assert term.penalty_increment(result.result.model) >= target / test.spec.dt_safety * (1.0 - 1e-12)
    assert s["contact_added_mass_max"] > 0.0


def test_periodic_selective_keeps_momentum_zero_and_masses_only_grow(selective_runs):
    """Nothing outside the sphere and its images acts on it, and every contact force on an image
    lands on its source (action and reaction on real nodes): the total momentum starts at zero
    and stays zero, also while the selective term adds mass (v' = m v / m'). Measured: at most
    2.0e-14 of sum |m v| (round-off of the sums over ~1 000 nodes); asserted 1e-12 (float64's
    2.2e-16 times the 3 832 steps, each adding its round-off). Masses never fall (no step with a
    lighter node), they grow only on surface nodes, and the six poles, which touch the images
    from the start, are among them."""
    test, result = selective_runs["periodic"]
    probe = test.probe
    assert len(probe.momentum) == result.summary["steps"] + 1  # the start's forces, then every step
    assert max(probe.momentum) <= 1e-12 * max(probe.scale)
    assert probe.lighter_steps == 0
    term = next(t for t in test._terms if t.name == "contact_mass")
    assert np.all(term.mass >= term.mass0)
    grown = np.flatnonzero(term.mass > term.mass0)
    model = result.result.model
    assert grown.size == result.summary["contact_mass_nodes"]
    assert np.isin(grown, model.surface_nodes).all()
    X = model.geometry.X
    r = X - X.mean(axis=0)
    for axis in range(3):
        for sign in (-1.0, 1.0):
            pole = int(np.argmax(sign * r[:, axis] / np.linalg.norm(r, axis=1)))
            assert pole in grown, (axis, sign)


def test_periodic_selective_keeps_the_energy_balance(selective_runs):
    """ETOTAL = ALLKE + ALLIE + ALLVD + ALLFD + ALLCE - ALLWK (ALLWK: the cell's work F : dH and
    the accretion's kinetic-energy loss, both booked) stays at its start. Measured 5.7e-5 of the
    run's largest energy with selective mass scaling, 3.2e-5 without (the scheme's own drift in
    this cell); asserted 1e-3, a tenth of the solver's warning level (ENERGY_ERROR_WARNING, 1 %),
    17x the measured value. The accretion's loss is booked (3.3e-5 of the same scale, 2.9e-4 mJ)."""
    s = selective_runs["periodic"][1].summary
    assert s["stopped_by"] == "programme completed"
    assert s["energy_balance_error"] < 1e-3
    assert s["contact_mass_energy"] > 0.0


def test_periodic_and_wall_cells_agree_with_selective_mass_scaling(selective_runs):
    """The sphere squeezed on its own images and the sphere in six walls at the mirror scale are
    the same problem (docs/contact.md "Walls as mirrors"); with selective mass scaling in both,
    Sigma_a agrees within 2 % of the wall cell's final value from 5 % strain on, the tolerance
    of the cells without it at this mesh (tests/compaction/test_periodic_wall_agreement.py).
    Measured: 0.65 % (0.70 % without selective mass scaling)."""
    assert _axial_difference(selective_runs["periodic"][1], selective_runs["walls"][1]) < 0.02


def test_periodic_selective_resume_gives_the_same_bits(one_sphere, tmp_path):
    """A periodic run resumed from a checkpoint taken after mass was added ends with the same
    curve and masses, bit for bit, as the uninterrupted run."""
    spec = _spec("periodic", to_strain=0.08, checkpoint_every=400)
    first = CompactionTest(spec, out_dir=tmp_path / "a", packing=one_sphere).run()
    assert first.summary["contact_added_mass_max"] > 0.0
    folder = tmp_path / "b"
    folder.mkdir()
    for name in ("checkpoint.h5", "compaction.json"):
        shutil.copy(tmp_path / "a" / name, folder / name)
    again = CompactionTest(spec, out_dir=folder, packing=one_sphere).run(resume=True)
    for key in ("Sigma_a", "Sigma_r", "relative_density", "work"):
        assert np.array_equal(again.macro[key], first.macro[key]), key
    assert np.array_equal(again.result.model.masses.mass, first.result.model.masses.mass)
    assert again.summary["contact_mass_energy"] == first.summary["contact_mass_energy"]


@pytest.mark.slow
def test_selective_mass_scaling_moves_the_periodic_curve_little(selective_runs, one_sphere):
    """The periodic cell with and without selective mass scaling (the springs then set the
    increment: 6 783 steps against 3 832): Sigma_a within 2 % (the issue's accuracy criterion)
    of the geometric run's final value from 5 % strain on. Measured 0.086 % (Sigma_r 0.65 %); the
    wall cell's curve moves by 0.37 % (Sigma_r 1.5 %)."""
    geometric = CompactionTest(_spec("periodic", selective=False), packing=one_sphere).run()
    assert geometric.summary["increment_limited_by"].startswith("penalty springs")
    assert _axial_difference(selective_runs["periodic"][1], geometric) < 0.02
