"""The tangent-moduli probe (compaction.moduli): an elastic cube against the continuum, the
probe's bookkeeping, and the simple-cubic lattice of elastic spheres in both cells."""

import numpy as np
import pytest

from mpfem.compaction import CompactionSpec, CompactionTest
from mpfem.compaction.moduli import orthotropic
from mpfem.errors import InputError
from mpfem.mesh.lattice import lattice_packing

from .test_compaction import MCC, cube_cell, lame

#: Iso pre-strain (axial Hencky, compressive) before the probe: the walls only push, so the
#: probe needs a compressive state whose stress (~10 MPa here) exceeds the probe's change
#: (~0.25 MPa at h = 1e-4), else the +h probe lifts the cube off the walls.
PRESTRAIN = 0.002


def continuum_tangent(E, nu, strain):
    """Cauchy tangent (MPa) d sigma_i / d E_j of the homogeneous elastic continuum at the
    diagonal Hencky strain ``strain`` (3,): Kirchhoff T = C E (the solver's hypoelastic update
    integrates the log strain exactly, test_compaction), sigma = T / J, J = exp(tr E); by
    central differences of that closed form (an independent reference of the probe)."""
    lam, mu = lame(E, nu)
    C = lam * np.ones((3, 3)) + 2 * mu * np.eye(3)

    def sigma(e):
        return C @ e / np.exp(e.sum())

    h = 1e-7
    return np.column_stack([(sigma(strain + h * d) - sigma(strain - h * d)) / (2 * h) for d in np.eye(3)])


def test_elastic_cube_probe_gives_the_continuum_stiffness():
    """One elastic cube filling the wall cell, iso pre-strain 0.2 %, then the probe: C equals the
    continuum tangent (lambda + 2 mu on the diagonal, lambda off it, plus the ~10 MPa
    pre-stress term of the Cauchy measure) within 2 %. The wall springs are in series with
    the cube: compliance c = 2 h / (1.5 f K L) per axis (h = 0.5 mm element, f = 100, K = 1667
    MPa, L = 1 mm), so C_measured = C (I + c C)^-1 ~ C - c C^2: 0.6 % low on the diagonal, 1.6 %
    off it (c (2 C_11 + C_12) / 1) -- hence 2 %. Measured: -0.4 % and -0.6 %. Symmetric within
    the 2 % of issue 14 (measured ~1e-9: the cube's symmetry); relaxed within the stated 2 %."""
    spec = CompactionSpec(steps=[{"path": "iso", "to_strain": PRESTRAIN}, {"probe": "moduli"}], model="elastic",
                          **MCC, friction=0.0, mass_scaling=None, history_every=100, wall_penalty_scale=100.0)
    result = CompactionTest(spec, packing=cube_cell(divisions=2)).run()
    s = result.summary
    assert s["stopped_by"] == "programme completed"
    m = s["moduli"]
    C = np.array(m["C"])
    ref = continuum_tangent(MCC["E"], MCC["nu"], np.full(3, -PRESTRAIN))
    assert np.allclose(C, ref, rtol=0.02, atol=0.0), (C, ref)
    assert m["asymmetry"] < 0.02
    assert m["relaxation"] < 0.02
    assert m["G"] is None and m["probe_strain"] == 1e-4
    assert m["anisotropy"] == pytest.approx(1.0, abs=0.01)  # an isotropic cube, isotropic strain
    assert s["programme"][-1]["kind"] == "probe"


def test_orthotropic_constants_of_an_isotropic_stiffness():
    """The compliance route: the isotropic C (lambda, mu) gives back E and nu exactly."""
    lam, mu = lame(1300.0, 0.35)
    out = orthotropic(lam * np.ones((3, 3)) + 2 * mu * np.eye(3))
    assert np.allclose(out["E"], 1300.0, rtol=1e-12)
    assert all(v == pytest.approx(0.35, rel=1e-12) for v in out["nu"].values())
    assert out["asymmetry"] == 0.0 and out["anisotropy"] == pytest.approx(1.0)


def test_probe_step_keys_are_checked():
    with pytest.raises(InputError, match="probe"):
        CompactionSpec(steps=[{"path": "iso", "to_strain": 0.01}, {"probe": "bulk"}])
    with pytest.raises(InputError, match="no target"):
        CompactionSpec(steps=[{"path": "iso", "to_strain": 0.01}, {"probe": "moduli", "to_strain": 0.02}])


def test_regression_moduli_option_appends_a_probe_step():
    """`mpfem compact --moduli`: the plain run becomes step[0] and a probe step follows."""
    from mpfem.compaction._cli import with_moduli_probe

    spec = with_moduli_probe(CompactionSpec(path="iso", to_density=0.7, duration=1e-3))
    steps = spec.programme_steps()
    assert [s.label() for s in steps] == ["Iso to_density=0.7", "probe moduli"]
    assert steps[0].duration == 1e-3 and spec.duration is None


def test_probe_segment_survives_a_checkpoint(tmp_path):
    """The probe's stage sums travel through the programme term's checkpoint (HDF5, lists kept
    as lists), and the probe comes back to the start strains at its end."""
    from mpfem.compaction.programme import Programme, ProgrammeControl, ProgrammeStep

    steps = [ProgrammeStep(path="iso", to_strain=0.01).check("step[0]"), ProgrammeStep(probe="moduli").check("step[1]")]
    prog = Programme(steps, 0.6, 1300.0)
    seg0 = prog.current
    prog.advance(seg0.end_time(), 1.0, 1.0)
    seg = prog.current
    assert seg.stop == "probe"
    assert seg.stages == 10  # the settle hold and the normal stages (a cell without shear)
    t_mid = seg.t_start + 1.9 * seg.duration / seg.stages  # late in the first probe's hold
    prog.observe(t_mid, np.arange(1.0, 7.0))
    assert np.allclose(seg.strain(t_mid) - seg.strain_start, [1e-4, 0.0, 0.0])
    assert np.allclose(seg.strain(0.9 * seg.duration / seg.stages + seg.t_start), seg.strain_start)  # settling
    assert np.allclose(seg.strain(seg.end_time()), seg.strain_start)
    control = ProgrammeControl(prog, [], np.ones(3), 0.6)
    from mpfem.io.checkpoint import read_checkpoint, write_checkpoint

    write_checkpoint(tmp_path / "c.h5", {"programme": control.checkpoint_state()}, {"builder": "test"})
    prog.segments = []
    control.restore_state(read_checkpoint(tmp_path / "c.h5")[0]["programme"])
    assert prog.current.probe[1][2] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0] and prog.current.probe[1][3] == 1
    assert prog.current.stages == 10


def _sphere_probe(cell, symmetric=False):
    """One elastic sphere (R 0.5, spacing 1, mesh 0.15 mm: the simple-cubic lattice in the
    periodic cell), frictionless, iso pre-strain 8 % in 3e-3 s, probe h = 1e-3 (the contacts'
    stiffness C h ~ 0.3 MPa), shipped penalties; ``symmetric``: the mirror-symmetric mesh."""
    spec = CompactionSpec(cell=cell, steps=[{"path": "iso", "to_strain": 0.08, "duration": 3e-3},
                                            {"probe": "moduli", "probe_strain": 1e-3}],
                          model="elastic", friction=0.0, history_every=100)
    packing = lattice_packing("sc", 1, 0.5, 1.0, 0.15, symmetric=symmetric)
    return CompactionTest(spec, packing=packing).run().summary["moduli"]


def _assert_probes_match(walls, periodic):
    """The claims of issue 14's probe match (test_simple_cubic_sphere_periodic_probe_matches_the_wall_probe)."""
    Cw, Cp = np.array(walls["C"]), np.array(periodic["C"])[:3, :3]
    print("walls", Cw.round(1).tolist(), walls["asymmetry"], walls["relaxation"])
    print("periodic", np.array(periodic["C"]).round(1).tolist(), periodic["asymmetry"], periodic["relaxation"])
    for m in (walls, periodic):
        assert m["relaxation"] < 0.02
        assert m["asymmetry"] < 0.02
    assert Cw.sum() == pytest.approx(Cp.sum(), rel=0.05)
    off = ~np.eye(3, dtype=bool)
    assert np.diag(Cw).mean() == pytest.approx(np.diag(Cp).mean(), rel=0.10)
    assert Cw[off].mean() == pytest.approx(Cp[off].mean(), rel=0.10)
    assert walls["G"] is None and len(periodic["G"]) == 3


@pytest.mark.slow
def test_simple_cubic_sphere_periodic_probe_matches_the_wall_probe():
    """Issue 14: the elastic limit (one elastic sphere, the sc lattice) probed in the periodic
    cell and in the wall cell. Frictionless, the contact of the sphere with its image is by
    symmetry that of a sphere on a rigid flat wall, so the two cells carry the same stiffness up
    to (i) the penalty springs, which differ between a particle pair and a particle on a wall
    (3.9 % in stress at the shipped scale 1 over the closed-die path before the mirror walls,
    test_periodic) and (ii) the image being a translate, not a mirror, of the sphere's mesh, so
    each face's contact is discretised differently (the three axes of one cell differ by 4-28 %
    on this coarse mesh, measured). Claims (set before the measurement): both probes relaxed (the
    stated 2 %) and symmetric (issue 14: 2 %); the bulk response, the sum of the 3x3 block's
    entries (the stress response to an iso strain, each axis's discretisation averaged), within
    5 % (3.9 % penalty + 1 %); the cubic averages C11 (mean diagonal) and C12 (mean off-diagonal)
    within 10 % (the axis-to-axis scatter averaged over three axes). The periodic cell's shear
    block is not checked here: a frictionless sc lattice resists shear only through its
    pre-stress (a free-rotation mode; test_elastic_cube_filling_the_periodic_cell_gives_the_
    continuum_shear_modulus checks G). Measured at the shipped defaults (the nodal
    master stiffness, contact.penalty.DEFAULT_MASTER_STIFFNESS, in the periodic cell): walls C = [[354, 66, 72],
    [66, 264, 56], [71, 55, 318]], periodic [[339, 69, 71], [69, 306, 67], [71, 67, 325]] MPa;
    bulk 1322 / 1383 (4.6 %), mean diagonal 312 / 323 (3.6 %), mean off-diagonal 64.3 / 68.7
    (6.8 %); asymmetry 0.42 % / 0.20 %, relaxation 6.5e-7 / 9.3e-7 (before the fix the periodic
    run blew up in the probe: docs/compaction.md). With the issue-15 defaults (contact scale
    1.25, walls 2.5, selective mass scaling on the walls, off on the periodic cell): bulk 1388 /
    1355 (2.4 %), mean diagonal 328 / 319 (2.9 %), mean off-diagonal 67.4 / 66.4 (1.4 %); with
    selective scaling on the periodic cell too its bulk is 1234 (12.5 %, compaction.cell
    PERIODIC_CONTACT_MASS_SCALING). With the session-7 defaults (contact 2.5, walls 5; the probe's
    stages sqrt(1 + a) longer with selective scaling, CompactionTest.probe_inertia_factor):
    bulk 1508 / 1573 (4.1 %), mean diagonal 349 / 358 (2.5 %), mean off-diagonal 76.7 / 82.8
    (7.4 %), asymmetry 0.41 % / 0.13 %; with the plain stages the walls' probe did not settle
    (bulk 1258, asymmetry 2.0 %). The frictionless sphere spins up in both cells
    during the loading (a free rotation, driven by the faceted caps), so the state probed is one
    of many; the margin of the bulk claim is small (docs/compaction.md)."""
    _assert_probes_match(_sphere_probe("walls"), _sphere_probe("periodic"))


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="the mirror-symmetric sphere spins up in the periodic cell: each pole node, "
                   "pressed into its image's pole vertex, is equally near all the facets around that vertex and the "
                   "contact takes one of them (tie to the lower index), whose tilted normal gives the sphere a torque "
                   "(0.85 N mm at a static 1 % squeeze, cap forces ~4 N), and the self-contact is unstable to the turn "
                   "(docs/contact.md); the bulk differs by 17 % (docs/compaction.md)")
def test_mirror_symmetric_sphere_periodic_probe_matches_the_wall_probe():
    """The same claims as test_simple_cubic_sphere_periodic_probe_matches_the_wall_probe on the
    mirror-symmetric sphere (an octant meshed and reflected, mesh.primitives.sphere(symmetric=
    True)): its translate across a cell face is its mirror image, so by symmetry the periodic cell
    is the wall cell, up to the penalty springs. Measured: walls C = [[362, 87, 86], [87, 374, 87],
    [86, 87, 362]] MPa (cubic, asymmetry 0.08 %), periodic [[334, 74, 69], [74, 327, 69], [68, 68,
    303]]: bulk 1620 against 1384 (17 %); the periodic sphere turns from the first increments on
    (the reason above), the wall cell's does not (a pole on a plane has no facet to choose)."""
    _assert_probes_match(_sphere_probe("walls", symmetric=True), _sphere_probe("periodic", symmetric=True))


def _probe_programme():
    from mpfem.compaction.programme import Programme, ProgrammeStep

    steps = [ProgrammeStep(path="iso", to_strain=0.01).check("step[0]"), ProgrammeStep(probe="moduli").check("step[1]")]
    prog = Programme(steps, 0.6, 1300.0)
    prog.advance(prog.current.end_time(), 1.0, 1.0)
    return prog


def test_probe_damping_acts_in_the_holds_only_and_books_its_dissipation():
    """ProbeDamping, the wall cell's kinetic damping: nothing during the loading step and the
    probe's ramps; in a hold, nothing while the on-step kinetic energy sum m |v + dt/2 f / m|^2 / 2 rises, and
    when it falls every node's on-step velocity becomes zero (exactly: v = -dt/2 f / m) and the
    kinetic energy it had is its ALLVD (the solver's ALLKE formula, an independent code path).
    The periodic cell's holds: f = -alpha m v and its dissipation alpha dt sum m v^2 (the work
    of that dashpot force over dt)."""
    from mpfem.compaction.moduli import ProbeDamping
    from mpfem.solver._kernels import on_step_kinetic_energy

    prog = _probe_programme()
    seg = prog.current
    stage = seg.duration / seg.stages
    term = ProbeDamping(prog)
    term.mass = np.array([2.0e-9, 3.0e-9])
    term.inv_mass = 1.0 / term.mass
    assert not term.in_hold(seg.t_start - 1e-9) and not term.in_hold(seg.t_start + 0.5 * seg.ramp)
    assert not term.in_hold(seg.t_start + stage + 0.5 * seg.ramp)  # the next stage's ramp
    t_hold = seg.t_start + seg.ramp + 0.5 * (stage - seg.ramp)
    assert term.in_hold(t_hold)

    class _S:
        t, dt, v, force = t_hold, 1e-8, np.array([[1.0, 2.0, 0.0], [0.0, 0.0, 3.0]]), np.array([[1e-9, 0.0, 0.0],
                                                                                              [0.0, 0.0, -2e-9]])

    term.apply(None, _S)  # the first increment of the search: nothing changes
    assert np.array_equal(_S.v, [[1.0, 2.0, 0.0], [0.0, 0.0, 3.0]]) and term.energies()["ALLVD"] == 0.0
    _S.v = 0.5 * _S.v  # the kinetic energy fell: a peak has passed
    ke = on_step_kinetic_energy(term.mass, _S.v, _S.force, term.inv_mass, 0.5 * _S.dt)
    term.apply(None, _S)
    assert on_step_kinetic_energy(term.mass, _S.v, _S.force, term.inv_mass, 0.5 * _S.dt) == pytest.approx(0.0, abs=1e-30)
    assert term.energies()["ALLVD"] == ke and term.summary()["resets"] == 1
    _S.t = seg.t_start + stage + 0.5 * seg.ramp  # a ramp: no reset however the energy moves
    v_ramp = np.ones((2, 3))
    _S.v = v_ramp.copy()
    term.apply(None, _S)
    assert np.array_equal(_S.v, v_ramp) and term.summary()["resets"] == 1
    prog.probe_shear = True  # the periodic cell's holds: f = -alpha m v, its work alpha dt sum m v^2
    from mpfem.compaction.moduli import probe_damping_alpha, probe_hold

    alpha, before = probe_damping_alpha(probe_hold(seg)), term.dissipated
    _S.t, _S.force = t_hold, np.zeros((2, 3))
    term.apply(None, _S)
    assert np.allclose(_S.force, -alpha * term.mass[:, None] * v_ramp, rtol=1e-14)
    assert term.dissipated - before == pytest.approx(alpha * _S.dt * float(np.sum(term.mass * 3.0)), rel=1e-14)


def test_probe_damping_stops_a_slow_mode_at_its_first_peak():
    """Two uncoupled oscillators, a slow one (omega_1) holding 99 % of the energy and a fast one
    (omega_2 = 50 omega_1), integrated by the solver's central difference with ProbeDamping's
    reset: the energy left after one quarter period of the slow mode is below (omega_1 dt)^2
    (the reset comes within one increment of the slow mode's peak, where its displacement is
    |x| <= x0 omega_1 dt, so at most that fraction of its energy is left) plus the fast mode's
    1 %, reset too (its first peaks stop the slow mode early, which then restarts from rest).
    Reference: the oscillators' exact motion between resets."""
    from mpfem.compaction.moduli import stop_nodes
    from mpfem.solver._kernels import on_step_kinetic_energy

    m = np.array([1.0e-9, 1.0e-9])
    omega = np.array([1.0e4, 5.0e5])
    dt = 0.5 / omega[1]  # omega_2 dt = 0.5 (stable), omega_1 dt = 0.01
    x = np.array([[1.0e-3, 0.0, 0.0], [1.0e-3 * omega[0] / omega[1] * np.sqrt(0.01 / 0.99), 0.0, 0.0]])  # 99 % / 1 %
    v = np.zeros((2, 3))

    def energy(x, v, f):
        return on_step_kinetic_energy(m, v, f, 1.0 / m, 0.5 * dt) + 0.5 * float(np.sum(m * omega**2 * x[:, 0] ** 2))

    f = -(m * omega**2)[:, None] * x
    e0 = energy(x, v, f)
    ke_last, resets = 0.0, 0
    for _ in range(int(0.5 * np.pi / omega[0] / dt) + 20):  # a quarter of the slow period, and a margin
        ke = on_step_kinetic_energy(m, v, f, 1.0 / m, 0.5 * dt)
        if ke < ke_last:
            stop_nodes(v, f, 1.0 / m, 0.5 * dt)
            resets, ke = resets + 1, 0.0
        ke_last = ke
        v += dt * f / m[:, None]
        x += dt * v
        f = -(m * omega**2)[:, None] * x
    assert resets >= 1
    assert energy(x, v, f) / e0 < (omega[0] * dt) ** 2 + 0.01


def test_probe_damping_decays_an_oscillator_as_stated():
    """The periodic cell's holds (mass-proportional damping): a mass on a spring (omega = 20 alpha, underdamped) integrated by the solver's central
    difference with the damping kernel: over the first half of a hold its energy falls as
    exp(-alpha t) (the amplitude as exp(-alpha t / 2)), i.e. the amplitude by PROBE_DAMPING_DECAY
    (module docstring). Reference: the damped oscillator's exact decay; tolerance 10 % of the
    decade count (the discrete increment and the phase of the energy at the end, omega dt = 0.01)."""
    from mpfem.compaction.moduli import PROBE_DAMPING_DECAY, mass_damping, probe_damping_alpha

    hold = 1.0e-4
    alpha = probe_damping_alpha(hold)
    m, omega = 1.0e-9, 20.0 * alpha
    dt = 0.01 / omega
    x, v = np.array([[1.0e-3, 0.0, 0.0]]), np.zeros((1, 3))
    steps = int(0.5 * hold / dt)
    energy0 = 0.5 * m * omega**2 * x[0, 0] ** 2
    for _ in range(steps):
        f = -m * omega**2 * x
        mass_damping(f, v, np.array([m]), alpha)
        v += dt * f / m
        x += dt * v
    energy = 0.5 * m * omega**2 * x[0, 0] ** 2 + 0.5 * m * v[0, 0] ** 2
    decades = np.log10(energy0 / energy) / 2.0  # amplitude decades
    assert decades == pytest.approx(np.log10(1.0 / PROBE_DAMPING_DECAY), rel=0.1)


@pytest.mark.slow
def test_elastic_cube_filling_the_periodic_cell_gives_the_continuum_shear_modulus():
    """One elastic cube filling the periodic cell (it touches its own images on every face),
    iso pre-strain 0.2 %, friction 0.2, contact penalty scale 100, then the probe with the
    cell's shear stages: the faces stick (the probe's shear traction mu h ~ 0.06 MPa is far
    below the friction limit 0.2 x ~6 MPa), so the tiled cubes are a continuous elastic medium
    in shear and G_23 = G_13 = G_12 = mu (the Lame constant; the pure shear has no spin and
    changes no volume, so the Cauchy tangent is mu up to pre-stress terms |p| / mu ~ 1 %) within
    3 % (that and the stick springs in series, ~0.2 % at scale 100); the normal-shear terms
    vanish by the cube's symmetry, below 2 % of mu. Measured: G 558.4-559.0 against 555.6 MPa
    (+0.5 %), normal-shear terms <= 4.0 MPa (0.7 %); ~7 min CPU (1.3 M increments). The normal
    block is not checked: this cube's is 7-9 % below the continuum's and its first column
    asymmetric (7.5 %), an open finding (docs/compaction.md)."""
    spec = CompactionSpec(cell="periodic", steps=[{"path": "iso", "to_strain": PRESTRAIN}, {"probe": "moduli"}],
                          model="elastic", **MCC, friction=0.2, mass_scaling=None, history_every=100,
                          contact_penalty_scale=100.0)
    m = CompactionTest(spec, packing=cube_cell(divisions=2)).run().summary["moduli"]
    _, mu = lame(MCC["E"], MCC["nu"])
    C = np.array(m["C"])
    assert m["relaxation"] < 0.02
    assert all(g == pytest.approx(mu, rel=0.03) for g in m["G"].values()), m["G"]
    assert np.abs(C[3:, :3]).max() < 0.02 * mu and np.abs(C[:3, 3:]).max() < 0.02 * mu
    assert m["shear_anisotropy"] == pytest.approx(1.0, abs=0.01)
