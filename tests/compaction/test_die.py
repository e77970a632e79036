"""The die cell (``[cell] kind = "die"``) against Janssen-Walker and the force balance of the compact.

Two dies, both run with the shipped defaults of the die cell:

* a solid elastic slug (one particle, a gmsh cylinder filling the die, D = H = 2 mm, edge 0.25 mm)
  compacted to an axial strain of 2 %: every wall node slides down the die wall (the slip
  grows with the height, u = eps z, and passes the elastic stick mu g ~ 3e-4 mm above the
  lowest ~1 % of the height), so Janssen's assumptions hold and the closed loop is sharp;
* a small granular die packing (8 granules, ``random_packing(cylinder=...)``, 80-face surfaces),
  where the particles' contact patches spread along the wall in all directions and only part of
  the friction points along the axis: there the reduction recovers the *mobilised* wall friction,
  which the Coulomb law bounds by mu_wall.

Dynamic noise (measured, slug, mu = 0, end of loading): |F_T - F_B| / F_T = 0.26 % (edge 0.25
mm), 2.6 % with edge 0.15 mm; granular die: 0.5 %.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mpfem.compaction.cell import CompactionSpec, CompactionTest
from mpfem.mesh.packing import mesh_packing, overlaps, random_packing
from mpfem.mesh.packing_io import Packing, Particle, read_packing, write_packing
from mpfem.mesh.primitives import solid_cylinder

D = H = 2.0  # mm, the slug's die
SLUG_EDGE = 0.25  # mm, element edge of the slug
SLUG_STRAIN = 0.02  # axial strain: elastic, 40 MPa in the oedometer
#: mu = 0: equal punch forces within the measured dynamic noise (0.26 % slug, 0.5 % granular) x ~4.
EQUAL_FORCES = 0.01
#: F_B / F_T against exp(-4 mu K H / D) with the measured K: Janssen's section-uniform stress and
#: constant K are approximations near the punch corners (measured 0.4 % at mu 0.1, 1.8 % at 0.3 on
#: the edge-0.25 slug, 3.4 % on edge 0.15, which also has 2.6 % dynamic noise).
JANSSEN_TOLERANCE = 0.05
#: Recovered mu: the noise on F_T - F_B (2.6 % of F_T at most, above) over the wall's normal
#: force (~2 F_T here: 4 K H / D F_T, K ~ 0.5) is ~0.013 in mu; the stick zone at the bottom
#: punch lowers it by ~1-5 % (measured 0.098 for 0.1, 0.291 for 0.3 on the edge-0.25 slug).
MU_ABSOLUTE, MU_RELATIVE = 0.015, 0.10
MUS = (0.0, 0.1, 0.3)


@pytest.fixture(scope="module")
def slug_packing():
    mesh = solid_cylinder(D / 2, H, SLUG_EDGE, (D / 2, D / 2))
    return Packing(np.zeros(3), np.array([D, D, H]), [Particle.from_mesh(0, mesh)],
                   cylinder={"diameter": D, "height": H, "axis": 2, "centre": [D / 2, D / 2]})


@pytest.fixture(scope="module")
def slug_runs(slug_packing):
    out = {}
    for mu in MUS:
        spec = CompactionSpec(cell="die", wall_friction=mu, to_strain=SLUG_STRAIN, model="elastic")
        out[mu] = CompactionTest(spec, packing=slug_packing).run()
    return out


def test_frictionless_die_gives_equal_punch_forces(slug_runs):
    s = slug_runs[0.0].summary
    assert s["punch_force_top"] > 0
    assert abs(s["punch_force_top"] - s["punch_force_bottom"]) <= EQUAL_FORCES * s["punch_force_top"]
    # an elastic slug in a frictionless die: sigma_r = nu / (1 - nu) sigma_z (oedometer); the
    # measured K also sees the punch corners: within 10 %
    nu = CompactionSpec().nu
    assert s["die_analysis"]["stress_ratio"] == pytest.approx(nu / (1 - nu), rel=0.10)


def test_bottom_force_falls_with_wall_friction_as_janssen(slug_runs):
    ratios = []
    for mu in MUS:
        r = slug_runs[mu]
        s = r.summary
        ratio = s["punch_force_bottom"] / s["punch_force_top"]
        ratios.append(ratio)
        K = s["die_analysis"]["stress_ratio"]
        height = r.macro["height"][-1]
        assert ratio == pytest.approx(math.exp(-4.0 * mu * K * height / D), rel=JANSSEN_TOLERANCE)
    assert ratios[0] > ratios[1] > ratios[2]


def test_reduction_recovers_the_wall_friction(slug_runs):
    for mu in MUS:
        got = slug_runs[mu].summary["die_analysis"]["wall_friction"]
        assert abs(got - mu) <= MU_ABSOLUTE + MU_RELATIVE * mu, (mu, got)


def test_die_outputs(slug_runs, slug_packing):
    r = slug_runs[0.1]
    s = r.summary
    for key in ("punch_force_top", "punch_force_bottom", "die_analysis"):
        assert key in s
    assert set(s["die_analysis"]) >= {"wall_friction", "janssen_walker_mean_stress"}
    # sigma_T >= sigma_JW >= sigma_B: the Janssen-Walker mean lies between the punch stresses
    area = math.pi * D**2 / 4
    mean = s["die_analysis"]["janssen_walker_mean_stress"]
    assert s["punch_force_bottom"] / area <= mean <= s["punch_force_top"] / area
    # relative density over the die's volume pi D^2 / 4 H(t); curve axial stress = F_T / A
    m = r.macro
    solid = slug_packing.solid_volume
    assert m["relative_density"][-1] == pytest.approx(solid / (area * m["height"][-1]), rel=1e-6)
    assert s["curve"][-1]["axial_cauchy"] == pytest.approx(m["punch_force_top"][-1] / area, rel=1e-9)
    assert s["curve"][-1]["lateral_cauchy"] == pytest.approx(m["radial_stress_mean"][-1], rel=1e-9)
    # the sensors see the radial stress: both within 30 % of the whole wall's mean
    for key in ("radial_stress_lower", "radial_stress_upper"):
        assert s[key] == pytest.approx(m["radial_stress_mean"][-1], rel=0.3)


def test_die_cell_from_the_compaction_file(tmp_path):
    from mpfem.compaction.config import read_config

    f = tmp_path / "die.toml"
    f.write_text('[cell]\nkind = "die"\ndiameter = 2.5\nwall_friction = 0.2\n')
    spec = CompactionSpec(**read_config(f)["spec"])
    assert (spec.cell, spec.diameter, spec.wall_friction) == ("die", 2.5, 0.2)
    from mpfem.errors import InputError

    with pytest.raises(InputError, match="die packing"):
        CompactionTest(spec)  # the embedded default packing is a box


# -- a granular die ------------------------------------------------------------------------------
GRANULAR = {"n": 8, "cylinder": (2.4, 2.0), "subdivisions": 1, "seed": 0}
GRANULAR_STRAIN = 0.5
GRANULAR_MU = 0.3
#: the compact's axial balance F_T - F_B = friction on the die wall, up to inertia: the dynamic
#: noise of the granular die (0.5 % of F_T measured at mu = 0 before 2026-12-15; 0.01 % now) x 4
BALANCE = 0.02


@pytest.fixture(scope="module")
def granular_packing(tmp_path_factory):
    gen = random_packing(GRANULAR["n"], cylinder=GRANULAR["cylinder"], subdivisions=GRANULAR["subdivisions"],
                         seed=GRANULAR["seed"])
    packing, _ = mesh_packing(gen)
    folder = tmp_path_factory.mktemp("die-packing")
    write_packing(packing, folder)
    return gen, folder


def test_cylinder_packing_is_inside_the_die_without_overlaps(granular_packing):
    gen, folder = granular_packing
    d, h = GRANULAR["cylinder"]
    doc = json.loads((folder / "packing.json").read_text())
    assert doc["cylinder"]["diameter"] == d and doc["cylinder"]["height"] == h
    assert np.all(overlaps(gen) < 0)
    for v, _ in gen.surfaces:
        assert np.hypot(v[:, 0] - d / 2, v[:, 1] - d / 2).max() < d / 2
        assert v[:, 2].min() > 0 and v[:, 2].max() < h
    p = read_packing(folder)
    assert p.relative_density == pytest.approx(p.solid_volume / (math.pi * d * d / 4 * h), rel=1e-6)


@pytest.fixture(scope="module")
def granular_runs(granular_packing):
    _, folder = granular_packing
    out = {}
    # The balance is checked without contact mass scaling (on by default since 2026-12-15): the
    # mass it adds to the contact nodes is inertia, and F_T - F_B - friction is the compact's
    # momentum rate. Measured at mu = 0 on this 8-granule die: 0.00-0.01 % of F_T without it,
    # 0.7 % (granules meshed each by gmsh) and 3.5 % (the template mesh) with it.
    for mu in (0.0, GRANULAR_MU):
        spec = CompactionSpec(packing=str(folder), cell="die", wall_friction=mu, to_strain=GRANULAR_STRAIN,
                              contact_mass_scaling=False)
        out[mu] = CompactionTest(spec).run()
    return out


def test_granular_die_balance_and_mobilised_friction(granular_runs):
    s0 = granular_runs[0.0].summary
    assert abs(s0["punch_force_top"] - s0["punch_force_bottom"]) <= BALANCE * s0["punch_force_top"]
    r = granular_runs[GRANULAR_MU]
    s = r.summary
    die = r.result.history["terms"]["die"]
    friction_on_wall = -float(die["axial_force"][-1])  # the body drags the die wall down
    assert s["punch_force_top"] - s["punch_force_bottom"] == pytest.approx(friction_on_wall,
                                                                          abs=BALANCE * s["punch_force_top"])
    mobilised = s["die_analysis"]["wall_friction"]
    assert 0 < mobilised <= GRANULAR_MU * (1 + BALANCE)  # Coulomb bounds the axial friction by mu N


def test_cli_die_from_the_compaction_file(tmp_path, capsys):
    """`mpfem packing --cylinder D H` then `mpfem compact --config` with kind = "die": exit 0, the
    experiment's quantities printed and in summary.json."""
    from mpfem.cli import main

    pk = tmp_path / "die"
    assert main(["packing", "--n", "8", "--cylinder", "2.4", "2.0", "--subdivisions", "1", "--out", str(pk)]) == 0
    f = tmp_path / "die.toml"
    f.write_text(f'[cell]\nkind = "die"\npacking = "{pk}"\nwall_friction = 0.2\n\n[[step]]\nto_strain = 0.5\n')
    capsys.readouterr()
    assert main(["compact", "--config", str(f), "--out", str(tmp_path / "out"), "--pictures", "0"]) == 0
    out = capsys.readouterr().out
    assert "die (D = 2.4 mm): punch force top" in out and "reduction (fit.die)" in out
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["punch_force_top"] > 0 and "janssen_walker_mean_stress" in s["die_analysis"]
