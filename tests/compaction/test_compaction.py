"""Numerical compaction tests: continuum limit, strain-path control, restart, multi-particle."""

import json
import shutil

import h5py
import numpy as np
import pytest

from mpfem.compaction import CompactionSpec, CompactionTest, LoadingPath
from mpfem.mesh.packing_io import Packing, Particle
from mpfem.mesh.primitives import box

#: J2 with a yield stress no path reaches: the hypoelastic update integrates the log strain
#: exactly in a homogeneous test, so the continuum solution is linear in Hencky strain.
NEVER_YIELDS = ((0.0, 1.0e6),)
MCC = dict(E=1500.0, nu=0.35, density=1.48e-9)


def cube_cell(edge=1.0, divisions=3):
    """One cube-shaped particle that fills its box exactly."""
    mesh = box([edge] * 3, [divisions] * 3)
    return Packing(np.zeros(3), np.full(3, edge), [Particle.from_mesh(0, mesh)])


def lame(E, nu):
    mu = E / (2 * (1 + nu))
    return E * nu / ((1 + nu) * (1 - 2 * nu)), mu


def test_elastic_cube_in_closed_die_gives_the_continuum_stress():
    """One elastic cube filling the cell, closed die to 1 % axial strain: the macroscopic
    Kirchhoff stresses are T_a = (lambda + 2 mu) E_a and T_r = lambda E_a within 1 %. The wall
    springs add a penetration g = p h / (1.5 f K) per wall (f the penalty scale, h the element
    size); at the compaction default f = 1 that is 0.3 % strain on this coarse cube, so the test
    uses f = 100 (0.003 %) to compare with the continuum."""
    spec = CompactionSpec(path="closed-die", to_strain=0.01, **MCC, hardening=NEVER_YIELDS, friction=0.0,
                          duration=2e-5, mass_scaling=None, history_every=20, wall_penalty_scale=100.0)
    result = CompactionTest(spec, packing=cube_cell()).run()
    lam, mu = lame(MCC["E"], MCC["nu"])
    m = result.macro
    assert m["E_a"][-1] == pytest.approx(0.01, rel=1e-9)
    assert m["T_a"][-1] == pytest.approx((lam + 2 * mu) * 0.01, rel=0.01)
    assert m["T_r"][-1] == pytest.approx(lam * 0.01, rel=0.01)


@pytest.mark.parametrize("path", ["sr=1/3", "iso", "sr=-1/6"])
def test_strain_path_holds_the_requested_ratio(path):
    """The cell follows ln(L_r/L_r0) = SR ln(L_a/L_a0) at every output: exactly for the walls,
    and within 1 % for the material itself (the cube's node extents, which include the penalty
    penetration) once the axial strain exceeds 0.2 %."""
    spec = CompactionSpec(path=path, to_strain=0.02, **MCC, hardening=((0.0, 20.0),), friction=0.0,
                          duration=3e-5, mass_scaling=None, history_every=10, wall_penalty_scale=100.0)
    test = CompactionTest(spec, packing=cube_cell())
    sr = LoadingPath.parse(path).strain_ratio
    result = test.run()
    m = result.macro
    sel = m["E_a"] > 0.002
    assert np.allclose(m["E_r"][sel], sr * m["E_a"][sel], rtol=1e-9)  # regression pin: walls by construction
    x = result.result.state.x
    L = x.max(axis=0) - x.min(axis=0)
    E = np.log(1.0 / L)  # compressive positive
    assert 0.5 * (E[0] + E[1]) == pytest.approx(sr * E[2], rel=0.01, abs=1e-4)


@pytest.fixture(scope="module")
def small_packing():
    """Eight irregular granules (R ~ 0.3 mm), coarse meshes: a seeded, overlap-free packing."""
    from mpfem.mesh.packing import mesh_packing, random_packing

    packing, _ = mesh_packing(random_packing(8, seed=1, radius=0.3), size=0.2)
    return packing


def smoke_spec(**kw):
    """Closed die from 0.40 to 0.65 with the default loading time. (Stopping during the
    rearrangement stage, e.g. at 0.55, leaves ALLKE/ALLIE near 0.1: little plastic work yet.)"""
    return CompactionSpec(path="closed-die", to_density=0.65, history_every=50, **kw)


def test_multi_particle_closed_die_densifies_quasi_statically(small_packing):
    """Eight J2 granules, closed die, friction 0.2: the cell densifies to the target with an
    energy balance error under 2 % and ALLKE/ALLIE under 5 % over the second half."""
    result = CompactionTest(smoke_spec(), packing=small_packing).run()
    s = result.summary
    assert s["relative_density_final"] == pytest.approx(0.65, rel=1e-6)  # regression pin: walls by construction
    assert s["relative_density_final"] > s["relative_density_initial"] + 0.1
    assert s["energy_balance_error"] < 0.02
    assert s["max_ke_ie_ratio"] < 0.05
    assert s["axial_stress_final"] > s["curve"][len(s["curve"]) // 2]["axial_cauchy"] > 0


def test_restart_from_checkpoint_ends_with_the_same_history(small_packing, tmp_path):
    """A compaction resumed from its last checkpoint (as after a kill) ends with exactly the same
    macroscopic history as the uninterrupted run."""
    spec = CompactionSpec(path="closed-die", to_density=0.48, history_every=50, checkpoint_every=500)
    first = CompactionTest(spec, out_dir=tmp_path / "a", packing=small_packing).run()
    folder = tmp_path / "b"
    folder.mkdir()
    shutil.copy(tmp_path / "a" / "checkpoint.h5", folder / "checkpoint.h5")
    shutil.copy(tmp_path / "a" / "compaction.json", folder / "compaction.json")
    again = CompactionTest(spec, out_dir=folder, packing=small_packing).run(resume=True)
    for key in ("T_a", "T_r", "relative_density", "complementary_work"):
        assert np.array_equal(again.macro[key], first.macro[key]), key
    saved = json.loads((folder / "summary.json").read_text())
    assert saved["steps"] == first.summary["steps"]
    with h5py.File(folder / "compact.h5") as f, h5py.File(tmp_path / "a" / "compact.h5") as g:
        for key in g["history/particles"]:  # per-particle rows: before the resume from the checkpoint
            assert np.array_equal(f["history/particles"][key][()], g["history/particles"][key][()]), key
        assert sorted(f["snapshots"]) == sorted(g["snapshots"])
        for k in g["snapshots"]:
            assert np.array_equal(f["snapshots"][k]["x"][()], g["snapshots"][k]["x"][()]), k


#: The earlier default job's contact figures (penalty scale 1, walls 2, selective mass scaling
#: off; 12 303 steps at 8.5e-8 s, cut by the springs; main b9daa32, measured idle, 2026-12-15):
#: max_penetration (mm), overlap_volume_fraction_max, wall_penetration_max (mm).
EARLIER_DEFAULT_CONTACT = {"max_penetration": 11.578e-3, "overlap_volume_fraction_max": 0.4214e-2,
                           "wall_penetration_max": 5.148e-3}


@pytest.mark.slow
def test_the_default_job_runs_at_its_target_increment_and_penetrates_no_deeper():
    """Issue 15's claim of the shipped defaults (selective mass scaling on, contact scale 2.5,
    walls 5 since session 7; 1.25 / 2.5 before): `mpfem compact`'s default job (27 granules to rho 0.85, ~20 CPU s) takes every
    increment at the mass-scaling target (its own setting, not a figure of this code: contact never
    cuts it, the summary says "elements"), and its penetration, overlap volume and wall
    penetration stay at or below those of the earlier default, another run whose springs set
    the increment (measured 5.07 um, 0.168 %, 1.86 um: 56-64 % below, so no tolerance; at
    f = 1.25 9.55 um, 0.347 %, 4.20 um)."""
    from mpfem.compaction.cell import DEFAULT_TARGET_DT

    s = CompactionTest(CompactionSpec()).run().summary
    assert s["increment_limited_by"] == "elements"
    assert s["dt_min"] == pytest.approx(DEFAULT_TARGET_DT, rel=1e-12)
    assert s["steps"] * DEFAULT_TARGET_DT == pytest.approx(s["time"], rel=1e-3)
    for key, earlier in EARLIER_DEFAULT_CONTACT.items():
        assert s[key] <= earlier, key
