"""The default loading time scales with the cell: wave transits of the mass-scaled cell."""

import math
import shutil

import numpy as np
import pytest

from mpfem.compaction.cell import DEFAULT_TARGET_DT, DEFAULT_TIME_PER_VOLUME_STRAIN, CompactionSpec, CompactionTest
from mpfem.compaction.programme import (
    CONTACT_MASS_PER_PENALTY_SCALE, COUNT_CONTACT_MASS_IN_TRANSIT, TRANSITS_PER_VOLUME_STRAIN, cell_transit_time)
from mpfem.mesh.packing_io import Packing, Particle
from mpfem.mesh.primitives import box

#: The MCC granule of the continuum tests (tests/compaction/test_compaction.py): E MPa, nu, t/mm^3.
MCC_E, MCC_NU, MCC_RHO = 1500.0, 0.35, 1.48e-9


def test_transit_time_is_the_cell_over_the_wave_speed():
    """Unscaled: L / c_d with c_d = sqrt(M / rho), M = K + 4/3 G the P-wave modulus (an
    independent form of the same speed); mass-scaled: L over the element size per increment."""
    E, nu, rho = 1500.0, 0.35, 1.48e-9
    K, G = E / (3 * (1 - 2 * nu)), E / (2 * (1 + nu))
    c = math.sqrt((K + 4.0 * G / 3.0) / rho)
    assert cell_transit_time((2.0, 2.0, 2.0), 0.1, E, nu, rho, None) == pytest.approx(2.0 / c, rel=1e-12)
    slow = cell_transit_time((2.0, 2.0, 2.0), 0.1, E, nu, rho, 2e-7)
    assert slow == pytest.approx(2.0 * 2e-7 / (0.9 * 0.1), rel=1e-12)
    # a cell 8x the volume (216 granules instead of 27, same mesh size) takes twice as long
    assert cell_transit_time((4.0, 4.0, 4.0), 0.1, E, nu, rho, 2e-7) == pytest.approx(2.0 * slow, rel=1e-12)


def test_default_job_keeps_its_loading_time():
    """The default packing: the transit rule (the contact mass not counted) is shorter, so the
    default 1.5e-3 s per unit strain stands, and the summary's rule says so."""
    test = CompactionTest(CompactionSpec(to_density=0.85))
    assert test.time_per_volume_strain(count_contact_mass=False) == DEFAULT_TIME_PER_VOLUME_STRAIN
    assert "the default" in test.loading_time_rule
    assert test.duration == pytest.approx(test.time_per_volume_strain() * math.log(0.85 / test.rd0), rel=1e-9)
    assert TRANSITS_PER_VOLUME_STRAIN > 0


def test_kinetic_energy_of_a_slow_closed_die_is_the_affine_column():
    """The premise of the loading-time rule: in a quasi-static closed-die loading the kinetic
    energy is that of the walls' affine motion, v(z) = v_top z / H, so ALLKE/ALLIE falls as the
    square of transit / loading time. Reference (analytic): one elastic cube (n = 4 cubes a side,
    Kuhn tets) filling the cell, E_a(t) = e S(t / T) (S the smooth step), v_top = H e S' / T with
    H = H0 exp(-E_a); the lumped masses lie in n + 1 layers (a layer's nodes share z) whose
    masses are the trapezoid rule's, so KE = M v_top^2 (1/3 + 1/(6 n^2)) / 2 ((1/6) M v^2 in the
    continuum). Loaded over T = 50 unscaled transits, the solver's ALLKE is that within 0.62 %
    from mid-loading to 90 % of T (the rest the wave the start of the loading leaves ringing; 4.8
    % at 20 transits), so 2 %; ALLIE is the uniaxial-strain energy (lambda + 2 mu) E_a^2 / 2 per
    volume within 0.6 % (the wall springs' penetration at f = 100 takes the rest), so 1.5 %; the
    summary's max_affine_ke_ie_ratio is the column's ratio, its fluctuation part nearly zero."""
    n, e, transits = 4, 0.01, 50.0
    E, nu, rho = MCC_E, MCC_NU, MCC_RHO
    packing = Packing(np.zeros(3), np.ones(3), [Particle.from_mesh(0, box([1.0] * 3, [n] * 3))])
    T = transits * cell_transit_time((1.0, 1.0, 1.0), 1.0 / n, E, nu, rho, None)
    spec = CompactionSpec(path="closed-die", to_strain=e, E=E, nu=nu, density=rho, hardening=((0.0, 1.0e6),),
                          friction=0.0, duration=T, mass_scaling=None, history_every=20, wall_penalty_scale=100.0)
    result = CompactionTest(spec, packing=packing).run()
    h = result.result.history
    r = h["time"] / T
    rows = (r >= 0.5) & (r <= 0.9)
    r = r[rows]
    S = r**3 * (10.0 - 15.0 * r + 6.0 * r * r)
    dS = 30.0 * r * r * (1.0 - r) ** 2
    v_top = np.exp(-e * S) * e * dS / T  # H0 = 1 mm
    column = 0.5 * rho * 1.0 * v_top**2 * (1.0 / 3.0 + 1.0 / (6.0 * n * n))
    np.testing.assert_allclose(h["energy"]["ALLKE"][rows], column, rtol=0.02)
    p_wave = E * (1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu))
    ie = 0.5 * p_wave * (e * S) ** 2
    np.testing.assert_allclose(h["energy"]["ALLIE"][rows], ie, rtol=0.015)
    # the summary's split (compaction.quasi_static): the affine part is the column's, largest at
    # mid-loading ((S' / S)^2 falls after it), measured 0.59 % above it (2 %, as the KE); the
    # fluctuation is the start's ringing, measured 2e-6 of it (1 %)
    s = result.summary
    assert s["max_affine_ke_ie_ratio"] == pytest.approx(float(np.max(column / ie)), rel=0.02)
    assert s["max_fluctuation_ke_ie_ratio"] < 0.01 * s["max_affine_ke_ie_ratio"]


def test_regression_the_transit_can_count_the_contact_mass():
    """With selective mass scaling the cell carries a times more mass than the mass-scaled model
    during the run; counting it makes the transit sqrt(1 + a) longer (a wave speed goes as one
    over the root of the density), a = CONTACT_MASS_PER_PENALTY_SCALE x f. Off (the shipped rule)
    the default job keeps its 1.5e-3 s; on, its 390 transits take 2.88e-3 s per unit strain. A
    regression pin of the rule and its switch (the same formula); the physics it rests on is the test above and
    benchmarks/bench_quasi_static.py (docs/compaction.md "Loading time"); the 2.88e-3 s is a
    regression pin of the default packing's transit (its median edge 0.161 mm) at the shipped
    contact scale (2.2953633e-3 s at f = 1.25)."""
    test = CompactionTest(CompactionSpec(to_density=0.85))
    off = test.time_per_volume_strain(count_contact_mass=False)
    assert "not counted" in test.loading_time_rule
    on = test.time_per_volume_strain(count_contact_mass=True)
    assert "counting the" in test.loading_time_rule
    a = CONTACT_MASS_PER_PENALTY_SCALE * test.spec.contact_penalty_scale
    assert on == pytest.approx(2.8842657e-3, rel=1e-6)  # measured, f = 2.5 (a = 2.75)
    # a cell whose transits are longer than the default either way: the ratio is the root
    slow = CompactionTest(CompactionSpec(to_density=0.85, mass_scaling={"target_dt": 4.0 * DEFAULT_TARGET_DT}))
    ratio = slow.time_per_volume_strain(count_contact_mass=True) / slow.time_per_volume_strain(count_contact_mass=False)
    assert ratio == pytest.approx(math.sqrt(1.0 + a), rel=1e-12)
    assert off == DEFAULT_TIME_PER_VOLUME_STRAIN < on
    assert test.time_per_volume_strain() == (on if COUNT_CONTACT_MASS_IN_TRANSIT else off)
    # without selective scaling there is no contact mass to count
    plain = CompactionTest(CompactionSpec(to_density=0.85, contact_mass_scaling=False))
    assert plain.time_per_volume_strain(count_contact_mass=True) == DEFAULT_TIME_PER_VOLUME_STRAIN


def test_the_kinetic_split_survives_a_resume(tmp_path):
    """The split's rows travel in the checkpoint: a run resumed from its last checkpoint reports
    the same max_affine_ke_ie_ratio and max_fluctuation_ke_ie_ratio, to the bit, as the
    uninterrupted run (the elastic cube of the test above, loaded over 20 transits)."""
    n = 3
    packing = Packing(np.zeros(3), np.ones(3), [Particle.from_mesh(0, box([1.0] * 3, [n] * 3))])
    T = 20.0 * cell_transit_time((1.0, 1.0, 1.0), 1.0 / n, MCC_E, MCC_NU, MCC_RHO, None)
    spec = CompactionSpec(path="closed-die", to_strain=0.01, E=MCC_E, nu=MCC_NU, density=MCC_RHO,
                          hardening=((0.0, 1.0e6),), friction=0.0, duration=T, mass_scaling=None, history_every=20,
                          checkpoint_every=400, wall_penalty_scale=100.0)
    first = CompactionTest(spec, out_dir=tmp_path / "a", packing=packing).run()
    folder = tmp_path / "b"
    folder.mkdir()
    for name in ("checkpoint.h5", "compaction.json"):
        shutil.copy(tmp_path / "a" / name, folder / name)
    again = CompactionTest(spec, out_dir=folder, packing=packing).run(resume=True)
    assert first.summary["steps"] > spec.checkpoint_every  # the checkpoint lies inside the run
    for key in ("max_affine_ke_ie_ratio", "max_fluctuation_ke_ie_ratio"):
        assert first.summary[key] is not None and again.summary[key] == first.summary[key], key


def test_split_kinetic_energies_are_the_affine_field_sums():
    """``split_kinetic_energies`` (one serial pass, what ``AffineKinetic.record`` keeps per row)
    against the (n, 3) affine field of ``affine_velocity`` summed in numpy (another code path):
    six walls moving at different speeds on each axis, random positions, velocities and masses.
    Both are sums of n positive terms (recursive summation: relative error at most (n + 4) eps
    each), so (2 n + 8) eps bounds their difference; and affine + fluctuation + the cross term
    sum m w.(v - w) is the whole kinetic energy (an identity) to the same bound."""
    from types import SimpleNamespace

    from mpfem.compaction.quasi_static import affine_velocity, split_kinetic_energies, wall_motion

    class Wall:
        def __init__(self, p0, velocity):
            self.p0, self.velocity = np.asarray(p0, float), np.asarray(velocity, float)

        def position(self, t):
            return self.p0 + self.velocity * t

    walls = []
    for i, (vlo, vhi) in enumerate(((0.1, -0.3), (0.0, -0.2), (0.05, -0.5))):
        walls += [Wall(np.eye(3)[i] * 0.0, np.eye(3)[i] * vlo), Wall(np.eye(3)[i] * 2.0, np.eye(3)[i] * vhi)]
    n = 5000
    rng = np.random.default_rng(3)
    state = SimpleNamespace(x=rng.random((n, 3)) * 1.9, v=rng.normal(size=(n, 3)) * 0.1, t=0.3, dt=1e-3)
    mass = rng.random(n) * 1e-6
    affine, fluctuation = split_kinetic_energies(state.x, state.v, mass, *wall_motion(walls, state))
    w, speed = affine_velocity(walls, state)
    assert np.allclose(speed, [-0.4, -0.2, -0.55], rtol=1e-6)  # the walls' closing speeds
    d = state.v - w
    bound = (2 * n + 8) * np.finfo(float).eps
    assert affine == pytest.approx(0.5 * np.sum(mass * np.sum(w * w, axis=1)), rel=bound)
    assert fluctuation == pytest.approx(0.5 * np.sum(mass * np.sum(d * d, axis=1)), rel=bound)
    total = 0.5 * np.sum(mass * np.sum(state.v * state.v, axis=1))
    cross = np.sum(mass * np.sum(w * d, axis=1))
    assert affine + fluctuation + cross == pytest.approx(total, rel=bound)
