"""The compaction cell against references it does not construct: the material's own state (the
deformed meshes) rather than the wall positions that drive it. The wall-side identities are kept
as regression pins (``test_regression_*``): they hold by construction of the walls."""

import numpy as np
import pytest

from mpfem.compaction import CompactionSpec, CompactionTest, LoadingPath
from mpfem.compaction.cell import COMPACTION_WALL_PENALTY_SCALE

from .test_compaction import MCC, NEVER_YIELDS, cube_cell, lame, small_packing  # noqa: F401  (fixture)


def _box_lengths(test, t):
    walls = test.walls()
    return np.array([walls[2 * i + 1].position(t)[i] - walls[2 * i].position(t)[i] for i in range(3)])


@pytest.mark.parametrize("path", ["sr=1/3", "iso", "sr=-1/6", "closed-die"])
def test_regression_walls_follow_the_strain_ratio(path):
    """Regression pin (the walls are placed by this formula): ln(L_r/L_r0) = SR ln(L_a/L_a0) at
    every time, to round-off. The material's own ratio is checked in test_compaction.py."""
    test = CompactionTest(CompactionSpec(path=path, to_strain=0.02, **MCC), packing=cube_cell())
    sr = LoadingPath.parse(path).strain_ratio
    for t in np.linspace(0.1, 1.0, 4) * test.duration:
        E = np.log(_box_lengths(test, t) / test.lengths0)
        assert E[0] == pytest.approx(sr * E[2], rel=1e-12, abs=1e-15)
        assert E[1] == pytest.approx(sr * E[2], rel=1e-12, abs=1e-15)


def test_regression_final_density_is_the_walls_target():
    """Regression pin (the final axial strain is solved from this formula): solid volume over the
    walls' final box volume is the target relative density, to round-off."""
    packing = cube_cell(edge=1.0)
    packing.box_max = packing.box_max * 1.25  # relative density 0.512
    test = CompactionTest(CompactionSpec(path="sr=1/6", to_density=0.7, **MCC), packing=packing)
    box = np.prod(_box_lengths(test, test.duration))
    assert test.solid_volume / box == pytest.approx(0.7, rel=1e-12)


def mean_boundary_strains(model, x):
    """Volume-averaged Hencky strains of one box-shaped part, from its boundary alone: by the
    average-strain theorem <eps_ii> = (1/V) int u_i n_i dA, i.e. the difference of the
    area-weighted mean displacements of opposite faces over the edge length (exact for any
    displacement field), then ln(1 + <eps_ii>); compressive positive."""
    from mpfem.mesh.core import boundary_faces

    tris, _ = boundary_faces(model.geometry.tets)
    X, u = model.geometry.X, x - model.geometry.X
    area = 0.5 * np.linalg.norm(np.cross(X[tris[:, 1]] - X[tris[:, 0]], X[tris[:, 2]] - X[tris[:, 0]]), axis=1)
    centre_u = u[tris].mean(axis=1)
    lo, hi = X.min(axis=0), X.max(axis=0)
    E = np.zeros(3)
    for i in range(3):
        top = np.all(np.isclose(X[tris][:, :, i], hi[i]), axis=1)
        bottom = np.all(np.isclose(X[tris][:, :, i], lo[i]), axis=1)
        mean = [np.average(centre_u[sel, i], weights=area[sel]) for sel in (top, bottom)]
        E[i] = -np.log(1.0 + (mean[0] - mean[1]) / (hi[i] - lo[i]))
    return E


def test_continuum_limit_at_the_shipped_wall_penalty():
    """One elastic cube filling the cell, closed die to 1 % axial strain, with the shipped wall
    penalty scale (5, the mirror rule at contact scale 2.5). Against the material's own mean
    Hencky strains (average-strain theorem: from the cube's boundary displacements, which
    include the penalty penetration) the Kirchhoff stresses are the continuum's,
    T_i = lambda tr(E) + 2 mu E_i, within 1 % (linear elasticity: the mean stress is C times the
    mean strain whatever the field; the rest is the 0.5 % nonlinearity at 1 % strain). Against
    the wall strains, as the cell reports them, the walls' springs make this coarse cube
    (h = 1/3 mm, penetration g = p h / (1.5 f K) per wall) softer: springs in series with the
    cube, error x / (1 + x) with x = c / f; c = 1/3 from the 25 % measured at scale 1 predicts
    14.3 / 11.8 / 6.3 % at scales 2 / 2.5 / 5 (measured 14.7 / 12.2 / 6.7 %), so the band is
    5-10 %; test_compaction.py checks the wall-strain limit at f = 100, and docs/compaction.md
    'Error bars on the main job' states the penalty error on the default
    packing."""
    spec = CompactionSpec(path="closed-die", to_strain=0.01, **MCC, hardening=NEVER_YIELDS, friction=0.0,
                          duration=2e-5, mass_scaling=None, history_every=20)
    assert spec.wall_penalty_scale == COMPACTION_WALL_PENALTY_SCALE == 5.0
    result = CompactionTest(spec, packing=cube_cell()).run()
    lam, mu = lame(MCC["E"], MCC["nu"])
    E = mean_boundary_strains(result.result.model, result.result.state.x)
    m = result.macro
    T_r = lam * E.sum() + mu * (E[0] + E[1])
    print(f"material strains {E}, T_a {m['T_a'][-1]:.3f} vs {lam * E.sum() + 2 * mu * E[2]:.3f}, "
          f"T_r {m['T_r'][-1]:.3f} vs {T_r:.3f}")
    assert m["T_a"][-1] == pytest.approx(lam * E.sum() + 2 * mu * E[2], rel=0.01)
    assert m["T_r"][-1] == pytest.approx(T_r, rel=0.01)
    wall_error = 1.0 - m["T_a"][-1] / ((lam + 2 * mu) * m["E_a"][-1])
    print(f"shipped wall penalty: axial stress {100 * wall_error:.1f} % below the continuum at the wall strain")
    assert 0.05 < wall_error < 0.10


def test_material_fills_the_box_at_the_reported_density(small_packing):
    """Eight J2 granules, closed die to 0.65 (defaults). The cell reports the relative density of
    undeformed particles in the walls' box; the material's own: its deformed meshes' volume
    over that box. Plastic flow keeps volume, so they differ by the elastic volume change,
    ln(V/V0) = -<p>/K, with <p> the particles' mean pressure, which by the average-stress
    theorem (frictionless walls: the solid carries the box's load) is Sigma_h V_box / V. The
    test: the two densities' ratio has that logarithm within 0.3 % of density (the contact
    overlaps, counted twice in V, are ~max_penetration times the contact area: < 0.1 %; the
    pressure's nonuniformity between particles does not matter for one K). Every node lies in
    the box within max_penetration."""
    test = CompactionTest(CompactionSpec(path="closed-die", to_density=0.65, history_every=50), packing=small_packing)
    result = test.run()
    x, tets = result.result.state.x, result.result.model.geometry.tets
    a, b, c, d = (x[tets[:, k]] for k in range(4))
    volume = np.abs(np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a))).sum() / 6.0
    lengths = _box_lengths(test, test.duration)
    box = float(np.prod(lengths))
    s = result.summary
    K = test.spec.E / (3.0 * (1.0 - 2.0 * test.spec.nu))
    mean_pressure = float(result.macro["Sigma_h"][-1]) * box / volume
    ratio = (volume / box) / s["relative_density_final"]
    print(f"material/reported density {ratio:.5f}, exp(-<p>/K) {np.exp(-mean_pressure / K):.5f}, "
          f"<p> {mean_pressure:.2f} MPa")
    assert np.log(ratio) == pytest.approx(-mean_pressure / K, abs=0.003)
    assert abs(ratio - 1.0) > 0.003  # the elastic compression is resolved, not below the tolerance
    slack = s["max_penetration"] + 1e-9
    assert np.all(x >= test.box_min - slack) and np.all(x <= test.box_min + lengths + slack)
