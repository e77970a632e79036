"""Loading programmes on the wall cell: load, unload to zero axial stress, reload to a stress;
the unloading modulus against independent references; targets that cannot be reached."""

import numpy as np
import pytest

from mpfem.compaction import CompactionSpec, CompactionTest
from mpfem.compaction.programme import UNLOAD_END_FRACTION, UNLOADING_FIT_BAND

from .test_compaction import MCC, NEVER_YIELDS, cube_cell, lame

#: Elastic cube, closed die to 1 %: loading time 2e-5 s is 20 wave transits of the 1 mm cube
#: (no mass scaling), quasi-static; the wall penalty scale 100 makes the walls' compliance
#: 0.003 % strain (see test_compaction), negligible against the 1 % tolerances below.
CUBE = dict(**MCC, hardening=NEVER_YIELDS, friction=0.0, mass_scaling=None, history_every=10,
            wall_penalty_scale=100.0)
LOAD_STRAIN = 0.01
CUBE_STEPS = [{"path": "closed-die", "to_strain": LOAD_STRAIN, "duration": 2e-5},
              {"unload": True, "duration": 2e-5},
              {"path": "closed-die", "to_stress": 10.0, "duration": 1e-4}]


@pytest.fixture(scope="module")
def cube_run():
    return CompactionTest(CompactionSpec(steps=CUBE_STEPS, **CUBE), packing=cube_cell(divisions=2)).run()


def test_unloading_an_elastic_cube_ends_at_zero_stress_and_recovers_the_whole_strain(cube_run):
    """An elastic cube filling its box springs back to the initial box: springback strain =
    the loading strain within 2 % (the unloading stops at UNLOAD_END_FRACTION = 1 % of the
    peak stress, i.e. 1 % of the strain short of it), and the last row of the unloading step
    shows zero axial stress within 2 % of the peak (1 % stop criterion plus the ringing while
    the walls hold for at most history_every increments before that row)."""
    s = cube_run.summary
    unload = s["programme"][1]
    assert unload["kind"] == "unload"
    assert s["springback_strain"] == pytest.approx(LOAD_STRAIN, rel=0.02)
    assert abs(unload["residual_stress"]) <= 2 * UNLOAD_END_FRACTION * unload["stress_start"]
    assert unload["stress_start"] > 0.9 * s["programme"][0]["axial_stress_end"]


def test_unloading_modulus_of_an_elastic_cube_is_the_constrained_modulus(cube_run):
    """Closed die on a homogeneous elastic cube: the hypoelastic update integrates the log strain
    exactly, so the Kirchhoff stress is T_a = (lambda + 2 mu) E_a and the Cauchy stress
    sigma_a = T_a / J with J = exp(-E_a). The unloading modulus (least-squares slope over the
    stress band UNLOADING_FIT_BAND of the peak) equals the tangent d sigma_a / d E_a =
    (lambda + 2 mu)(1 + E_a) exp(E_a) at the middle of that band within 1 % (the curvature of
    sigma_a over the band is 0.01 %; 1 % covers the dynamic noise of the explicit run)."""
    lam, mu = lame(MCC["E"], MCC["nu"])
    M = lam + 2 * mu
    peak = cube_run.summary["programme"][1]["stress_start"]
    e_mid = 0.5 * sum(UNLOADING_FIT_BAND) * peak / M  # strain where sigma is mid-band (1st order)
    tangent = M * (1 + e_mid) * np.exp(e_mid)
    assert cube_run.summary["unloading_modulus"] == pytest.approx(tangent, rel=0.01)


def test_reload_to_a_stress_reaches_it_and_the_programme_completes(cube_run):
    """The third step reloads to 10 MPa and the programme ends there (status completed). The
    stop sees the stress filtered over STRESS_FILTER_INCREMENTS increments; the strain at the
    end matches the elastic law sigma_a = (lambda + 2 mu) E_a exp(E_a) = 10 MPa within 3 % (the
    filter's lag is 20 increments of travel, 0.5 % of the strain). The stress of the last
    history row is a single increment's reaction of the stiff (f = 100) wall, which rings by
    several MPa after the unloading's end (measured: row-to-row std 1.3-1.5 MPa over the last 10
    rows; a round-off-level change, renumbering the nodes, moved the last row from 10.1 to 7.6
    MPa): the mean of the last 10 rows of the step, within 10 % of 10 MPa (9.3 measured, the
    filter's lag)."""
    s = cube_run.summary
    assert s["status"] == "completed" and s["stopped_by"] == "programme completed"
    reload = s["programme"][2]
    sigma = np.asarray(cube_run.macro["Sigma_a"])[np.asarray(cube_run.macro["step"]) == 2]
    assert reload["axial_stress_end"] == pytest.approx(sigma[-1])
    assert np.mean(sigma[-10:]) == pytest.approx(10.0, rel=0.1)
    lam, mu = lame(MCC["E"], MCC["nu"])
    e = reload["axial_strain_end"]
    assert (lam + 2 * mu) * e * np.exp(e) == pytest.approx(10.0, rel=0.03)
    # the history follows the programme: one step index per row, in order
    assert np.all(np.diff(cube_run.macro["step"]) >= 0) and cube_run.macro["step"][-1] == 2


def test_density_measures_of_a_cube_filling_its_box(cube_run):
    """One cube filling its box: the solid fraction (deformed element volumes over box volume)
    is 1 up to the walls' penetration (the cube's faces stand p h / (1.5 f K) inside the
    walls): within 0.1 %; there is no other particle, so no overlap; the deepest wall
    penetration is positive and below 0.1 % of the edge (f = 100)."""
    m = cube_run.macro
    assert np.allclose(m["solid_fraction"], 1.0, atol=1e-3)
    assert np.all(m["overlap_volume_fraction"] == 0.0)
    s = cube_run.summary
    assert 0 < s["wall_penetration_max"] < 1e-3
    assert s["solid_fraction"] == pytest.approx(1.0, abs=1e-3)


def test_regression_a_stress_beyond_reach_stops_at_the_density_cap_and_says_so():
    """Regression pin (the cap is imposed by construction; what is checked is that the run says so). An elastic cube asked for 1 GPa with a density cap of 1.005: the step runs to the cap,
    the summary says status 'stopped' and names the cap, and a warning repeats it."""
    spec = CompactionSpec(path="closed-die", to_stress=1000.0, max_density=1.005, duration=2e-5, **CUBE)
    s = CompactionTest(spec, packing=cube_cell(divisions=2)).run().summary
    assert s["status"] == "stopped"
    assert "max_density = 1.005" in s["stopped_by"] and "never reached" in s["stopped_by"]
    assert any("stopped before the end" in w for w in s["warnings"])
    assert s["relative_density_final"] == pytest.approx(1.005, rel=1e-6)


def test_unloading_a_yielded_cube_is_elastic_with_the_constrained_modulus():
    """A J2 cube (sigma_y = 10 MPa, no hardening) in closed die to 1.5 % yields at E_a = sigma_y /
    (2 mu) = 0.9 %; past it the loading slope is the bulk modulus K (the deviator is held at
    sigma_y). Unloading is elastic as long as the deviator change 2 mu / (lambda + 2 mu) of the
    peak stays under 2 sigma_y (29 MPa -> 13 MPa < 20 MPa: no reverse yield), so the unloading
    modulus is lambda + 2 mu (x (1 + E_a) exp(E_a) for Cauchy, as above) within 1.5 %, clearly
    apart from K (40 % lower), and the springback strain is the elastic strain at the peak,
    T_a / (lambda + 2 mu), within 2 % (the 1 % stop criterion plus the filter's lag)."""
    LOAD = 0.015
    spec = CompactionSpec(steps=[{"path": "closed-die", "to_strain": LOAD, "duration": 4e-5},
                                 {"unload": True, "duration": 4e-5}],
                          **{**CUBE, "hardening": ((0.0, 10.0),)})
    result = CompactionTest(spec, packing=cube_cell(divisions=2)).run()
    s = result.summary
    lam, mu = lame(MCC["E"], MCC["nu"])
    M, K = lam + 2 * mu, lam + 2 * mu / 3
    load = result.macro["step"] == 0
    T_peak = result.macro["T_a"][load][-1]
    e_mid = LOAD - (1 - 0.5 * sum(UNLOADING_FIT_BAND)) * T_peak / M  # strain at mid-band
    assert s["unloading_modulus"] == pytest.approx(M * (1 + e_mid) * np.exp(e_mid), rel=0.015)
    assert s["unloading_modulus"] > 1.4 * K
    assert s["springback_strain"] == pytest.approx(T_peak / M, rel=0.02)


@pytest.mark.slow
def test_load_unload_reload_on_a_small_granule_packing():
    """Four J2 granules (coarse meshes, ~2 700 tets), the shipped defaults: closed die to 0.62,
    unload, reload to 5 MPa in one run (~50 s on 2 cores). The unloading ends at zero axial
    stress within 2 % of the peak (the 1 % stop plus the filter's lag); the packing springs
    back (springback > 0) to a density between the initial and the peak one; the reload reaches
    5 MPa (its last row within 10 %: the stress rings while the walls hold; plus the rise of
    the stress over the stop's filter lag, STRESS_FILTER_INCREMENTS increments, which the stop
    cannot see) and the energy balance closes within 1 % over the three steps. The lag term came
    with the issue-15 defaults: at the 2e-7 s target the 20 increments are 4 us instead of 1.6 us
    (penalty-limited 8.2e-8 s before), and this stiff little packing reloads at ~0.09 MPa/us, so
    the last row read 5.53 MPa (5.03 before; 4.76 with an 8-increment filter: the ringing)."""
    from mpfem.compaction.programme import STRESS_FILTER_INCREMENTS
    from mpfem.mesh.packing import mesh_packing, random_packing

    packing, _ = mesh_packing(random_packing(4, seed=1, radius=0.3), size=0.25)
    steps = [{"path": "closed-die", "to_density": 0.62}, {"unload": True},
             {"path": "closed-die", "to_stress": 5.0}]
    result = CompactionTest(CompactionSpec(steps=steps), packing=packing).run()
    s = result.summary
    sigma, t = np.asarray(result.macro["Sigma_a"]), np.asarray(result.result.history["time"])
    lag = STRESS_FILTER_INCREMENTS * s["dt"] * (sigma[-1] - sigma[-2]) / (t[-1] - t[-2])  # MPa
    load, unload, reload = s["programme"]
    assert s["status"] == "completed"
    assert abs(unload["residual_stress"]) <= 2 * UNLOAD_END_FRACTION * unload["stress_start"]
    assert s["springback_strain"] > 0
    assert s["relative_density_initial"] < unload["relative_density_end"] < load["relative_density_end"]
    assert abs(reload["axial_stress_end"] - 5.0) <= 0.1 * 5.0 + lag
    assert s["energy_balance_error"] < 0.01


def test_unloading_after_an_isostatic_step_takes_the_mean_stress_off_with_the_bulk_modulus():
    """Isostatic loading of the elastic cube to 0.5 % axial (1.5 % volume) strain, then unload:
    all walls move back, the mean stress is the measure, and the unloading modulus (mean Cauchy
    stress over volume strain) is the bulk modulus K: sigma_m = K E_v / J, J = exp(-E_v), whose
    tangent K (1 + E_v) exp(E_v) at mid-band it matches within 1.5 % (as for the closed die);
    the springback is the whole volume strain within 2 %."""
    spec = CompactionSpec(steps=[{"path": "iso", "to_strain": 0.005, "duration": 2e-5},
                                 {"unload": True, "duration": 2e-5}], **CUBE)
    s = CompactionTest(spec, packing=cube_cell(divisions=2)).run().summary
    unload = s["programme"][1]
    assert unload["measure"].startswith("mean stress")
    lam, mu = lame(MCC["E"], MCC["nu"])
    K = lam + 2 * mu / 3
    e_mid = 0.015 - (1 - 0.5 * sum(UNLOADING_FIT_BAND)) * unload["stress_start"] / K
    assert s["unloading_modulus"] == pytest.approx(K * (1 + e_mid) * np.exp(e_mid), rel=0.015)
    assert s["springback_strain"] == pytest.approx(0.015, rel=0.02)


def test_regression_a_strain_rate_ratio_vector_is_the_same_path_as_its_strain_ratio():
    """Regression pin (two spellings of one path give the same wall strains by construction). path = [0.5, 0.5, 1] (rates, compressive positive) drives the walls exactly as sr=1/2:
    the same wall strains at the end (to round-off) for the same density target."""
    ends = []
    for path in ([0.5, 0.5, 1.0], "sr=1/2"):
        spec = CompactionSpec(steps=[{"path": path, "to_density": 1.01, "duration": 1e-5},
                                     {"path": path, "to_density": 1.02, "duration": 1e-5}], **CUBE)
        test = CompactionTest(spec, packing=cube_cell(divisions=2))
        test.run()
        ends.append(test.programme.current.strain_end)
    assert np.allclose(ends[0], ends[1], rtol=1e-12, atol=0)
    assert ends[0][0] == pytest.approx(0.5 * ends[0][2], rel=1e-12)
