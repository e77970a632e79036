"""Contact-aware selective mass scaling (solver.contact_mass, ``solver.contact_mass_scaling``): a
block pressed onto a base between two walls, geometric (stiff) penalty springs, mass-scaled to a
target increment. Without the option the springs cut the increment; with it the run takes the
target, the mass goes only to the nodes in contact, momentum is kept where mass is added, the
energy balance closes and a resumed run has the same bits."""

import copy
import shutil

import numba
import numpy as np
import pytest

import mpfem
from mpfem.errors import InputError
from mpfem.solver import _kernels as solver_kernels
from mpfem.solver.contact_mass import grow_masses, grow_scratch, no_rows

#: Mass-scaling target (s): ~2x the unscaled element increment of these meshes (0.125 mm cells).
TARGET_DT = 5.0e-8
PRESS = 1.0e-5  # s, smooth-step press of the top wall by 5e-4 mm, then a hold
SCENE = {
    "material": {"mcc": {"model": "elastic", "E": 1500.0, "nu": 0.35, "density": 1.48e-9}},
    "part": [{"name": "base", "material": "mcc",
              "box": {"lengths": [2.0, 2.0, 0.5], "origin": [-1.0, -1.0, 0.0], "divisions": [8, 8, 2]}},
             {"name": "block", "material": "mcc",
              "box": {"lengths": [1.0, 1.0, 0.5], "origin": [-0.375, -0.375, 0.5], "divisions": [4, 4, 2]}}],
    "contact": {},
    "wall": [{"name": "top", "point": [0.0, 0.0, 1.0], "normal": [0.0, 0.0, -1.0],
              "displacement": {"direction": [0.0, 0.0, -1.0], "total": 5.0e-4, "duration": PRESS}},
             {"name": "bottom", "point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0]}],
    "solver": {"duration": 1.5 * PRESS, "mass_scaling": {"target_dt": TARGET_DT}, "contact_mass_scaling": True},
    "output": {"history_every": 5},
}


def _scene(selective=True):
    scene = copy.deepcopy(SCENE)
    scene["solver"]["contact_mass_scaling"] = selective
    return scene


@pytest.fixture(scope="module")
def runs():
    return {flag: mpfem.run(_scene(flag)) for flag in (False, True)}


def test_springs_cut_the_increment_without_the_option(runs):
    """The premise: the geometric springs alone bound the increment well below the target."""
    s = runs[False].summary
    assert s["increment_limited_by"].startswith("penalty springs")
    assert s["dt"] < 0.6 * TARGET_DT


def test_increment_is_the_target_while_in_contact(runs):
    """With the option every increment of the run is the requested target (to round-off), also
    while the walls and the pairs carry load (the top wall's reaction is the press force)."""
    result = runs[True]
    dt = np.asarray(result.history["dt"])[:-1]  # the last one is clipped to the end time
    force = np.asarray(result.history["walls"]["top"]["force"])[:, 2]
    active = np.asarray(result.history["terms"]["contact"]["active_pairs"])
    assert force.max() > 0.0 and active.max() > 0
    np.testing.assert_allclose(dt, TARGET_DT, rtol=1e-12)
    # the springs' bound with the added masses is at or above the target (the masses are sized
    # for it, or heavier where the springs' own frequency SPRING_OMEGA_DT asks for more)
    assert result.summary["penalty_increment"] >= TARGET_DT * (1 - 1e-9)


def test_added_mass_only_on_contact_nodes(runs):
    """Mass is added only to surface nodes within the skin of a wall or of the other part: the
    base's bottom face (bottom wall), the block's top face (top wall), the block's bottom face
    and the base's top face under the block's footprint (|x|, |y| <= 0.375 mm plus one cell);
    none inside either part or on the base's top face away from the block. The summary's
    fraction is the added mass over the model's mass."""
    result = runs[True]
    model = result.model
    added = model.masses.mass - mass_before(result)
    grown = np.flatnonzero(added > 0.0)
    X = model.geometry.X[grown]
    z = X[:, 2]
    on_walls = np.isclose(z, 0.0) | np.isclose(z, 1.0)
    under_block = np.isclose(z, 0.5) & np.all(np.abs(X[:, :2] - 0.125) <= 0.5 + 0.25 + 1e-9, axis=1)
    assert grown.size > 0 and np.all(on_walls | under_block)
    base = model.parts[model.part_index("base")]
    top_face = np.flatnonzero(np.isclose(model.geometry.X[:, 2], 0.5))
    top_face = top_face[(top_face >= base.node_start) & (top_face < base.node_stop)]
    far = top_face[np.any(np.abs(model.geometry.X[top_face, :2] - 0.125) > 0.5 + 0.25 + 1e-9, axis=1)]
    assert far.size > 0 and np.all(added[far] == 0.0)
    s = result.summary
    assert s["contact_added_mass_final"] == pytest.approx(added.sum() / mass_before(result).sum(), rel=1e-12)
    assert s["contact_added_mass_max"] >= s["contact_added_mass_final"] > 0.0
    assert s["contact_mass_nodes"] == grown.size


def test_target_is_within_the_assembled_critical_increment(runs):
    """The target is below 2 / sqrt(lambda_max(M^-1 (K + S))) of the assembled operator with the
    masses the run ended with (scipy eigsh on K and the touching walls' springs S, assembled
    apart from the solver: study.stability.critical_increment; contact springs are not in it).
    Measured: 1.02x the target before the mass was added, more after; the solver's Gershgorin
    rule, which the added mass is sized by, is the conservative one."""
    from mpfem.study.stability import critical_increment

    model = runs[True].model
    walls = [t for t in mpfem.Scene.from_dict(_scene()).build_terms() if getattr(t, "kind", "") == "wall"]
    for wall in walls:
        wall.bind(model)
    assert TARGET_DT <= critical_increment(model, walls)


def mass_before(result):
    """The model's masses after its own mass scaling (rebuilt: the run's model holds the grown ones)."""
    return mpfem.Scene.from_dict(_scene()).build_model().masses.mass


def test_energy_balance_closes(runs):
    """ETOTAL (with the kinetic energy the accretion takes, booked as the term's ALLWK) stays within
    1 % of the wall work (ENERGY_ERROR_WARNING), like the run without the option."""
    for flag in (False, True):
        E = runs[flag].history["energy"]
        assert np.max(np.abs(E["ETOTAL"] - E["ETOTAL"][0])) < 0.01 * np.max(np.abs(E["ALLWK"])), flag


def test_adding_mass_keeps_momentum_and_books_the_kinetic_energy():
    """grow_masses on random nodes: sum m v (half-step) and sum (m v + dt/2 f) (on-step) are the
    same before and after to round-off, and the energy it returns is the change of the solver's
    on-step kinetic energy (``on_step_kinetic_energy``, another code path) to round-off."""
    rng = np.random.default_rng(15)
    n = 200
    mass0 = rng.uniform(1e-9, 2e-9, n)
    mass, inv_mass = mass0.copy(), 1.0 / mass0
    v = rng.standard_normal((n, 3))
    force = rng.standard_normal((n, 3)) * 1e-2
    k_row = np.where(rng.uniform(size=n) < 0.5, rng.uniform(0.0, 5e3, n), 0.0)
    row0 = mass0 * (2.0 / 5e-8) ** 2
    half_dt, omega2_max, omega2_spring = 2.5e-8, (2.0 * 0.9 / 5e-8) ** 2, (0.9 / 5e-8) ** 2
    p_half, p_on = (mass[:, None] * v).sum(0), (mass[:, None] * v + half_dt * force).sum(0)
    ke0 = solver_kernels.on_step_kinetic_energy(mass, v, force, inv_mass, half_dt)
    k_row0 = k_row.copy()  # grow_masses clears it
    d_energy, added, new_nodes, omega2 = grow_masses(k_row, k_row.copy(), *no_rows(), row0, mass0, mass, inv_mass, v,
                                                     force, half_dt, omega2_max, omega2_spring, *grow_scratch(n))
    ke1 = solver_kernels.on_step_kinetic_energy(mass, v, force, inv_mass, half_dt)
    scale = np.abs(mass[:, None] * v).sum(0)
    assert new_nodes > 0 and added == pytest.approx((mass - mass0).sum(), rel=1e-12)
    np.testing.assert_allclose((mass[:, None] * v).sum(0), p_half, rtol=0, atol=1e-14 * scale.max())
    np.testing.assert_allclose((mass[:, None] * v + half_dt * force).sum(0), p_on, rtol=0, atol=1e-14 * scale.max())
    assert d_energy < 0.0 and d_energy == pytest.approx(ke1 - ke0, rel=1e-9)
    assert omega2 <= omega2_max * (1 + 1e-12)  # every node with springs within the target's frequency
    springs = k_row0 > 0.0  # and on its springs alone within omega2_spring
    assert np.all(k_row0[springs] / mass[springs] <= omega2_spring * (1 + 1e-12))


def test_rows_added_in_grow_masses_give_the_bits_of_add_springs():
    """Particle contact's rows formed and added inside grow_masses (the path of a term whose rows
    are the last springs) against row_springs' product added by add_springs before the call
    (the other path): the same masses, velocities, returns and row_used, bit for bit, on 1 and 2
    threads; some nodes carry wall springs too, some rows are zero, some nodes grow."""
    from mpfem.contact.penalty import ROW_SUM_HEADROOM

    rng = np.random.default_rng(9)
    n = 9000  # over two BLOCK_NODES blocks
    mass0 = rng.uniform(1e-9, 2e-9, n)
    row0 = mass0 * (2.0 / 5e-8) ** 2
    slaves = np.sort(rng.choice(n, n // 2, replace=False)).astype(np.int64)
    rows = np.where(rng.uniform(size=slaves.size) < 0.8, rng.uniform(0.0, 5e3, slaves.size), 0.0)
    k_wall = np.where(rng.uniform(size=n) < 0.1, rng.uniform(0.0, 3e3, n), 0.0)
    v, force = rng.standard_normal((n, 3)), rng.standard_normal((n, 3)) * 1e-2
    rest = (row0, mass0, 0.5e-8, (2.0 * 0.9 / 5e-8) ** 2, (0.9 / 5e-8) ** 2)
    runs = []
    for fused in (False, True):
        for threads in (1, 2) if numba.config.NUMBA_NUM_THREADS >= 2 else (1,):
            k_row, kw, mass, vv, used = k_wall.copy(), k_wall.copy(), mass0.copy(), v.copy(), np.zeros(slaves.size)
            rows_args = no_rows()
            if fused:
                rows_at = np.full(n, -1, dtype=np.int32)
                rows_at[slaves] = np.arange(slaves.size, dtype=np.int32)
                rows_args = (rows_at, rows, ROW_SUM_HEADROOM, used)
            else:
                np.multiply(rows, ROW_SUM_HEADROOM, out=used)  # row_springs
                solver_kernels.add_springs(k_row, slaves, used)
            before = numba.get_num_threads()
            numba.set_num_threads(threads)
            try:
                out = grow_masses(k_row, kw, *rows_args, rest[0], rest[1], mass, 1.0 / mass, vv, force, *rest[2:],
                                  *grow_scratch(n))
            finally:
                numba.set_num_threads(before)
            assert not k_row.any() and not kw.any()  # both cleared
            runs.append((out, mass.tobytes(), vv.tobytes(), used.tobytes()))
    assert runs[0][0][2] > 100  # nodes grew: not vacuous
    assert all(r == runs[0] for r in runs[1:])


def test_resume_gives_the_same_bits(tmp_path):
    """A run resumed from a checkpoint taken after mass was added ends with the same positions,
    masses and energies as the uninterrupted run."""
    from mpfem.scene import resume

    scene = _scene()
    scene["solver"]["duration"] = 0.5 * PRESS
    whole = mpfem.Scene.from_dict(scene).simulation(out_dir=tmp_path / "a", checkpoint_every=60).run()
    saved = tmp_path / "saved.h5"
    shutil.copy(tmp_path / "a" / "checkpoint.h5", saved)
    resumed = resume(saved)
    assert 0 < resumed._loop.state.step < whole.summary["steps"]
    again = resumed.run()
    assert np.array_equal(again.state.x, whole.state.x)
    assert np.array_equal(again.model.masses.mass, whole.model.masses.mass)
    for key, values in whole.history["energy"].items():
        assert np.array_equal(again.history["energy"][key], values), key


def test_rows_in_the_mass_pass_give_the_bits_of_the_copied_rows(runs, monkeypatch):
    """The pressed block's run with the particle contact's rows formed inside grow_masses (the
    scene's contact is the last spring term: the default path) against the same run with them
    added by add_springs before the pass (ParticleContact without spring_rows: the path of a
    contact that is not last): the same positions, masses and energies, bit for bit."""
    from mpfem.contact.penalty import ParticleContact

    monkeypatch.delattr(ParticleContact, "spring_rows")
    again = mpfem.run(_scene(True))
    whole = runs[True]
    assert whole.summary["contact_mass_nodes"] > 0  # mass was added: not vacuous
    assert np.array_equal(again.state.x, whole.state.x)
    assert np.array_equal(again.model.masses.mass, whole.model.masses.mass)
    for key, values in whole.history["energy"].items():
        assert np.array_equal(again.history["energy"][key], values), key


def test_option_is_checked():
    """A non-boolean option is an InputError naming the key."""
    scene = _scene()
    scene["solver"]["contact_mass_scaling"] = "yes"
    with pytest.raises(InputError, match="solver.contact_mass_scaling"):
        mpfem.Scene.from_dict(scene)


#: An elastic block thrown at a fixed wall through stiff geometric springs (scale 30, so that with
#: the selective masses every touching node is sized by its spring, not by its elements), without
#: bulk viscosity or friction: nothing dissipates, so ETOTAL (the accretion's kinetic-energy loss
#: booked as the term's ALLWK) must stay at its initial value through the impact and rebound.
IMPACT_SPEED = 2000.0  # mm/s, toward the wall
IMPACT = {
    "material": {"mcc": {"model": "elastic", "E": 1500.0, "nu": 0.35, "density": 1.48e-9}},
    "part": [{"name": "block", "material": "mcc", "velocity": [0.0, 0.0, -IMPACT_SPEED],
              "box": {"lengths": [1.0, 1.0, 0.5], "origin": [-0.5, -0.5, 0.01], "divisions": [4, 4, 2]}}],
    "wall": [{"name": "bottom", "point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0], "penalty_scale": 30.0}],
    "solver": {"duration": 3.0e-5, "mass_scaling": {"target_dt": TARGET_DT}, "contact_mass_scaling": True,
               "bulk_viscosity": [0.0, 0.0]},
    "output": {"history_every": 5},
}


def _impact_energy_gain(monkeypatch, spring_omega_dt=None):
    import mpfem.solver.contact_mass as contact_mass

    if spring_omega_dt is not None:
        monkeypatch.setattr(contact_mass, "SPRING_OMEGA_DT", spring_omega_dt)
    result = mpfem.run(copy.deepcopy(IMPACT))
    E = result.history["energy"]
    ke0 = 0.5 * mass_of(IMPACT) * IMPACT_SPEED ** 2
    force = np.abs(np.asarray(result.history["walls"]["bottom"]["force"])[:, 2])
    return (np.max(E["ETOTAL"]) - E["ETOTAL"][0]) / ke0, force


def mass_of(scene):
    return float(mpfem.Scene.from_dict(copy.deepcopy(scene)).build_model().masses.mass.sum())


def test_impact_through_stiff_springs_creates_no_energy(monkeypatch):
    """The f = 10 blow-up of the compaction cell (docs/contact.md): sized only for stability
    (omega dt = 2 safety = 1.8 at every touching node) a penalty impact integrated by central
    differences returns more energy than it took (a one-node oscillator's mean restitution at
    omega dt 1.8 is 1.35 over the entry phase, exact 1 at omega dt -> 0). With the springs'
    own frequency held at SPRING_OMEGA_DT the block rebounds without gaining energy. Measured:
    the largest ETOTAL gain over the impact energy (the block's initial kinetic energy, with its
    mass-scaled mass) is 0.51 % with the shipped rule and 29 % sized for stability only (10 %
    without selective mass scaling, where the springs cut the increment and the stiffest node
    sits at omega dt = 1.8); asserted below 1 % (the solver's energy warning, ENERGY_ERROR_WARNING)
    and above 5 % (the premise: the check sees the effect)."""
    gain, force = _impact_energy_gain(monkeypatch)
    assert force.max() > 0.0 and force[-1] == 0.0  # it hit the wall and left it
    gain_stability_only, _ = _impact_energy_gain(monkeypatch, spring_omega_dt=1.8)
    assert gain < 0.01
    assert gain_stability_only > 0.05
