"""Mixtures: several materials in one packing (issue 17.3), drawn by volume fraction, each with
its own [material.LABEL] table, with per-material outputs."""

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest

from mpfem.compaction import CompactionSpec, CompactionTest
from mpfem.compaction.cell import THESIS_PARTICLE_HARDENING
from mpfem.compaction.config import parse_config
from mpfem.errors import InputError
from mpfem.mesh.packing import draw_materials, parse_material_fractions
from mpfem.mesh.packing_io import Packing, Particle, read_packing, write_packing

#: Sphere radius, mesh size (mm) and the gap between neighbours as a fraction of the radius: a
#: coarse simple cubic cluster whose neighbours are known.
RADIUS = 0.25
MESH_SIZE = RADIUS / 2.5
GAP = 0.01
AXIAL_STRAIN = 0.12
#: The hard material's yield stresses are this multiple of the soft one's (the default table).
HARD_OVER_SOFT = 10.0
#: Two runs of the same physics whose materials are only named differently take the same
#: arithmetic in the same order; 1e-12 leaves room for a summation order changed by the
#: grouping of elements per material (measured: the curves agree to the bit).
SAME_PHYSICS_RTOL = 1e-12
#: Final axial stress (MPa) and relative density of the 2x2x1 one-material run on main before
#: mixtures (commit 06be938; 3.164061514956018), re-pinned as the defaults moved (each step
#: measured): the walls went to the mirror scale 2 and count only the springs within reach
#: (h-sphere: 3.381265092144803, +6.9 %), renumbering became the default (the sums' order
#: changes: round-off, one increment less), and the default hardening table became the
#: identified one (commit 9b8a824: 2.004588232815528 with the other two changes undone; with
#: all three, 2.061469531419171), then the re-identified one (after the mirror walls; measured on
#: the merged defaults, the final Sigma_a of this 2x2x1 run: 2.040681117915806, density unchanged).
#: The nodal master stiffness as the default (contact.penalty.DEFAULT_MASTER_STIFFNESS, h-nodal)
#: leaves both to the bit: no particle pair closes in this run (measured: coordination 0,
#: contact penetration 0; the four granules touch only the walls). The issue-15 defaults
#: (selective mass scaling on, contact scale 1.25, walls 2.5; h-pref) move it to
#: 2.2045899440665164, density unchanged (measured on this run: walls 2.5 alone 2.0702 (+1.4 %),
#: selective alone 2.2190 (+8.7 %), 600 steps at the 2e-7 s target instead of 1 240; a small,
#: fast cluster, ALLKE/ALLIE 7-10 % with or without, so the walls' heavier nodes show). The table
#: re-identified on those defaults (h-hard, 2026-12-15) moves it to 2.1542157799618424 (-2.3 %:
#: its first two rows, the strains this short run reaches, are 7 % lower), density unchanged; the
#: "active" narrow phase as the default (session 6: skipped slots keep their springs in the
#: contact-mass rows) to 2.1545118161482026 (+0.014 %). Session 7's compaction defaults (contact
#: scale 2.5, walls 5, and the table identified on them) move it to 2.091752362236578 (-2.9 %),
#: density unchanged (measured on this run: the scales alone 2.2802 (+5.8 %: the stiffer walls and
#: the mass they add, no particle pair closes), the table alone 2.0253 (-6.0 %: its first two rows
#: 13-15 % lower)).
SINGLE_MATERIAL_SIGMA_A = 2.091752362236578
SINGLE_MATERIAL_DENSITY = 0.5170159194434132


def cluster(nx, ny, nz, labels=None):
    from mpfem.mesh.primitives import sphere

    base = sphere(RADIUS, MESH_SIZE)
    spacing = 2.0 * RADIUS * (1.0 + GAP)
    particles = [Particle.from_mesh(k, base.translated((np.array(ijk) + 0.5) * spacing))
                 for k, ijk in enumerate(np.ndindex(nx, ny, nz))]
    for p, label in zip(particles, labels or [None] * len(particles)):
        p.material = label
    return Packing(np.zeros(3), np.array([nx, ny, nz]) * spacing, particles)


def test_fraction_draw_matches_the_volume_fractions_within_one_particle():
    """For unequal particle volumes and many seeds, each of two materials' drawn volume lies
    within the largest particle volume of its target F V (the granularity of one particle: no
    assignment of whole particles can do better in general); the same seed gives the same labels."""
    rng = np.random.default_rng(3)
    volumes = rng.lognormal(0.0, 0.4, 7)
    for seed in range(20):
        labels = draw_materials(volumes, {"binder": 0.3, "api": 0.7}, seed)
        binder = volumes[[label == "binder" for label in labels]].sum()
        assert abs(binder - 0.3 * volumes.sum()) <= volumes.max()
        assert labels == draw_materials(volumes, {"binder": 0.3, "api": 0.7}, seed)
    # equal particles: the fraction is met to the nearest particle (0.25 of 8 = 2 exactly)
    assert draw_materials(np.ones(8), {"a": 0.25, "b": 0.75}, 5).count("a") == 2


@pytest.mark.parametrize("text", ["a=0.5,b=0.6", "a=0.5,a=0.5", "a 0.5,b=0.5", "a=x,b=1", "a=0,b=1"])
def test_bad_material_fractions_are_input_errors(text):
    with pytest.raises(InputError):
        parse_material_fractions(text)


def test_labels_round_trip_through_the_packing_file_and_absent_means_one_material(tmp_path):
    write_packing(cluster(2, 1, 1, ["binder", "api"]), tmp_path / "mix")
    assert [p.material for p in read_packing(tmp_path / "mix").particles] == ["binder", "api"]
    write_packing(cluster(2, 1, 1), tmp_path / "one")
    doc = json.loads((tmp_path / "one" / "packing.json").read_text())
    assert all("material" not in e for e in doc["particles"])
    assert read_packing(tmp_path / "one").material_labels == []


def test_material_tables_parse_beside_the_single_material_table():
    """[material] keys stay the plain fields (the contract); [material.LABEL] tables go into
    ``materials``; a file without them parses exactly as before."""
    plain = parse_config({"material": {"E": 1000.0}})["spec"]
    assert plain == {"E": 1000.0}
    mixed = parse_config({"material": {"E": 1000.0, "binder": {"E": 200.0, "hardening": [[0.0, 5.0]]}}})["spec"]
    assert mixed == {"E": 1000.0, "materials": {"binder": {"E": 200.0, "hardening": ((0.0, 5.0),)}}}
    with pytest.raises(InputError, match="material.binder.colour"):
        parse_config({"material": {"binder": {"colour": 1}}})
    spec = CompactionSpec(**mixed, to_strain=0.1)
    assert CompactionSpec.from_json(spec.to_json()) == spec  # checkpoints carry the spec as JSON


@pytest.fixture(scope="module")
def hard_soft_run(tmp_path_factory):
    """The 2x2x2 cluster pressed closed-die: two diagonal columns (along z) hard, two soft."""
    folder = tmp_path_factory.mktemp("hardsoft")
    column = [k // 2 for k in range(8)]  # ndindex(2, 2, 2): particles 2c and 2c + 1 form column c
    labels = ["hard" if c in (0, 3) else "soft" for c in column]
    hard = tuple((e, HARD_OVER_SOFT * s) for e, s in THESIS_PARTICLE_HARDENING)
    spec = CompactionSpec(path="closed-die", to_strain=AXIAL_STRAIN, friction=0.0,
                          materials={"hard": {"hardening": hard}, "soft": {}})
    test = CompactionTest(spec, out_dir=folder, packing=cluster(2, 2, 2, labels))
    return folder, test.run()


def test_the_harder_columns_carry_the_higher_stress(hard_soft_run):
    """Parallel columns between the same rigid punches take the same axial strain; the column
    that yields later carries more stress (parallel springs under one displacement), so the hard
    particles end with the higher von Mises stress, while the soft ones, having yielded, show the
    larger plastic strain."""
    _, result = hard_soft_run
    m = result.summary["materials"]
    assert m["hard"]["particles"] == m["soft"]["particles"] == 4
    assert m["hard"]["von_mises_final"] > m["soft"]["von_mises_final"]
    assert m["soft"]["equivalent_plastic_strain_final"] > m["hard"]["equivalent_plastic_strain_final"]


def test_per_material_volume_fractions_sum_to_the_solid_fraction(hard_soft_run):
    """Both labels have equal solid volumes (equal spheres) and their volume fractions sum to the
    relative density (the cell's solid fraction) to round-off; /history/materials holds one row
    per history row."""
    folder, result = hard_soft_run
    m = result.summary["materials"]
    total = m["hard"]["volume_fraction"] + m["soft"]["volume_fraction"]
    assert total == pytest.approx(result.summary["relative_density_final"], rel=1e-12)
    assert m["hard"]["volume_fraction"] == pytest.approx(m["soft"]["volume_fraction"], rel=1e-12)
    with h5py.File(folder / "compact.h5") as f:
        rows = result.macro["relative_density"].size
        for name in ("hard", "soft"):
            for q in ("volume_fraction", "mean_stress", "von_mises", "equivalent_plastic_strain", "coordination"):
                assert f[f"history/materials/{name}/{q}"].shape == (rows,)
        vm = f["history/particles/von_mises"][-1]
        vol = f["history/particles/volume"][-1]
    hard = np.arange(8) // 2 % 3 == 0  # columns 0 and 3
    assert m["hard"]["von_mises_final"] == pytest.approx((vm * vol)[hard].sum() / vol[hard].sum(), rel=1e-12)


def test_a_label_without_a_material_table_exits_2_with_one_line(tmp_path):
    write_packing(cluster(2, 1, 1, ["binder", "api"]), tmp_path / "mix")
    cfg = tmp_path / "mix.toml"
    cfg.write_text('[material.binder]\nE = 500.0\n\n[cell]\npacking = "mix"\n\n[[step]]\nto_strain = 0.05\n')
    proc = subprocess.run([sys.executable, "-m", "mpfem", "compact", "--config", str(cfg), "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1
    assert "material.api" in proc.stderr and "[material.api]" in proc.stderr


def _curve(packing, **spec):
    test = CompactionTest(CompactionSpec(path="closed-die", to_strain=0.08, friction=0.0, **spec), packing=packing)
    return test.run()


@pytest.fixture(scope="module")
def one_material_run():
    return _curve(cluster(2, 2, 1))


def test_regression_a_single_material_run_is_unchanged(one_material_run):
    """The 2x2x1 cluster, one unlabelled material, plain spec: the final axial stress and
    density main gave before mixtures existed (commit 06be938, measured: the same bits); 1e-9
    leaves room for another CPU's libm only."""
    one = one_material_run
    assert float(one.macro["Sigma_a"][-1]) == pytest.approx(SINGLE_MATERIAL_SIGMA_A, rel=1e-9)
    assert float(one.macro["relative_density"][-1]) == pytest.approx(SINGLE_MATERIAL_DENSITY, rel=1e-9)


def test_two_identical_materials_under_two_labels_give_the_one_material_curve(one_material_run):
    """Another code path for the same physics: the default material named twice (two scene
    materials, two element groups) against one unlabelled material: the same axial stress and
    density at every history row, within SAME_PHYSICS_RTOL."""
    one = one_material_run
    two = _curve(cluster(2, 2, 1, ["a", "b", "b", "a"]), materials={"a": {}, "b": {}})
    assert "materials" not in one.summary and set(two.summary["materials"]) == {"a", "b"}
    for key in ("Sigma_a", "relative_density"):
        assert np.allclose(two.macro[key], one.macro[key], rtol=SAME_PHYSICS_RTOL, atol=0.0)


def test_packing_cli_writes_the_drawn_labels(tmp_path):
    """`mpfem packing --lattice sc --material-fraction a=0.25,b=0.75`: eight equal spheres, two
    of them a (0.25 of eight is exactly two), the labels in packing.json."""
    out = tmp_path / "lat"
    proc = subprocess.run([sys.executable, "-m", "mpfem", "packing", "--lattice", "sc", "--cells", "2", "--radius",
                           "0.25", "--spacing", "0.51", "--mesh-size", "0.1", "--material-fraction", "a=0.25,b=0.75",
                           "--seed", "4", "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    labels = [p.material for p in read_packing(out).particles]
    assert labels.count("a") == 2 and labels.count("b") == 6
    assert "material a: 0.2500 of the solid volume, 2 particles" in proc.stdout


def test_compact_cli_prints_one_line_per_material(tmp_path):
    """A mixture run from the compaction file: `mpfem compact` prints a line per label and
    summary.json carries `materials`."""
    write_packing(cluster(2, 1, 1, ["binder", "api"]), tmp_path / "mix")
    cfg = tmp_path / "mix.toml"
    cfg.write_text('[material.binder]\nE = 500.0\nhardening = [[0.0, 10.0]]\n\n[material.api]\n\n'
                   '[cell]\npacking = "mix"\n\n[[step]]\nto_strain = 0.05\n')
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "mpfem", "compact", "--config", str(cfg), "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "  binder: 1 particles" in proc.stdout and "  api: 1 particles" in proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["materials"]) == {"binder", "api"}


def test_a_mixture_resumes_from_its_checkpoint_with_the_same_history(tmp_path):
    """The spec's materials travel in the checkpoint as JSON: a resumed mixture run ends with
    the uninterrupted run's macroscopic history to the bit and still reports per material, its rows before the resume
    restored from the checkpoint."""
    import shutil

    packing = cluster(2, 2, 1, ["a", "b", "b", "a"])
    spec = CompactionSpec(path="closed-die", to_strain=0.08, friction=0.0, checkpoint_every=200,
                          materials={"a": {"hardening": ((0.0, 20.0),)}, "b": {}})
    first = CompactionTest(spec, out_dir=tmp_path / "a", packing=packing).run()
    folder = tmp_path / "b"
    folder.mkdir()
    for name in ("checkpoint.h5", "compaction.json"):
        shutil.copy(tmp_path / "a" / name, folder / name)
    again = CompactionTest(spec, out_dir=folder, packing=cluster(2, 2, 1, ["a", "b", "b", "a"])).run(resume=True)
    for key in ("Sigma_a", "relative_density"):
        assert np.array_equal(again.macro[key], first.macro[key]), key
    assert again.summary["materials"]["a"]["von_mises_final"] == pytest.approx(
        first.summary["materials"]["a"]["von_mises_final"], rel=1e-12)
    with h5py.File(folder / "compact.h5") as f, h5py.File(tmp_path / "a" / "compact.h5") as g:
        assert np.array_equal(f["history/materials/a/von_mises"][()], g["history/materials/a/von_mises"][()])
