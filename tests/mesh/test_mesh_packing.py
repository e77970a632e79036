"""Random packings: no overlaps, requested count, seed reproducibility; the packing file; the
embedded default packing."""

import json

import numpy as np
import pytest

from mpfem.errors import InputError
from mpfem.mesh.geometry import crossing_pairs, winding_number
from mpfem.mesh.packing import DEFAULT_PARTICLE_GAP, DEFAULT_WALL_GAP, overlaps, random_packing
from mpfem.mesh.packing_io import Packing, Particle, default_packing_path, read_packing, write_packing

N = 8
SEED = 1


@pytest.fixture(scope="module")
def packing():
    return random_packing(N, seed=SEED)


def _assert_apart(surfaces, gap):
    """Independent check of non-overlap: no two surfaces cross, and no vertex of one lies inside
    another (generalised winding number), for every pair whose boxes come within ``gap``."""
    for i, (va, fa) in enumerate(surfaces):
        for vb, fb in surfaces[i + 1:]:
            if np.any(va.min(axis=0) > vb.max(axis=0) + gap) or np.any(vb.min(axis=0) > va.max(axis=0) + gap):
                continue
            v = np.vstack([va, vb])
            f = np.vstack([fa, fb + len(va)])
            assert len(crossing_pairs(v, f)) == 0
            assert winding_number(va, vb, fb).max() < 0.5 and winding_number(vb, va, fa).max() < 0.5


def test_packing_has_the_requested_count_and_no_overlaps(packing):
    assert len(packing.granules) == N and len(packing.surfaces) == N
    # separating-plane clearance of every near pair is at least the requested gap (to round-off)
    assert overlaps(packing).max() <= -DEFAULT_PARTICLE_GAP * (1 - 1e-9)
    _assert_apart(packing.surfaces, DEFAULT_PARTICLE_GAP)


def test_packing_sits_inside_its_box_with_the_wall_gap(packing):
    for v, _ in packing.surfaces:
        assert np.all(v.min(axis=0) >= packing.box_min + DEFAULT_WALL_GAP * (1 - 1e-9))
        assert np.all(v.max(axis=0) <= packing.box_max - DEFAULT_WALL_GAP * (1 - 1e-9))


def test_relative_density_is_solid_over_box_volume(packing):
    box = np.prod(packing.box_max - packing.box_min)
    assert packing.relative_density == pytest.approx(packing.volumes.sum() / box, rel=1e-12)
    # a jammed random packing of a dozen granules in a box: wall effects keep it below bulk RCP (0.64)
    assert 0.35 < packing.relative_density < 0.64


def test_same_seed_same_packing_other_seed_other_packing(packing):
    again = random_packing(N, seed=SEED)
    other = random_packing(N, seed=SEED + 1)
    c = np.array([g.center for g in packing.granules])
    assert np.array_equal(c, np.array([g.center for g in again.granules]))
    assert not np.allclose(c, np.array([g.center for g in other.granules]))


def test_fixed_box_that_is_too_small_is_refused():
    with pytest.raises(InputError, match="jam|dense"):
        random_packing(4, box=(1.3, 1.3, 1.3), seed=0)


def test_granule_roughness_is_the_rms_radial_deviation():
    from mpfem.mesh.granule import fibonacci_directions, random_granule

    g = random_granule(np.random.default_rng(0), 0.43, 0.05)
    rel = g.relative_radius(fibonacci_directions(20000)) - 1
    # normalised on 4000 directions; 20 000 others agree to sampling error (~1 %)
    assert np.sqrt(np.mean(rel ** 2)) == pytest.approx(0.05, rel=0.02)
    assert abs(rel.mean()) < 0.005  # Legendre lobes of degree >= 2 have zero mean: R is the mean radius


def test_packing_file_round_trip(tmp_path, packing):
    from mpfem.mesh.packing import mesh_packing

    small = random_packing(3, seed=1)
    p, _ = mesh_packing(small, workers=1)
    path = write_packing(p, tmp_path / "pk")
    doc = json.loads(path.read_text())
    assert doc["format"] == "mpfem-packing" and doc["version"] == 1
    assert set(doc["particles"][0]) == {"id", "mesh", "surface", "volume", "centroid", "radius"}
    back = read_packing(tmp_path / "pk")
    assert back.n_particles == 3 and np.allclose(back.box_max, p.box_max)
    for a, b in zip(p.meshes(), back.meshes()):
        assert a.volume() == pytest.approx(b.volume(), rel=1e-12)
    assert back.relative_density == pytest.approx(p.relative_density, rel=1e-12)
    assert read_packing(path).n_particles == 3  # the json file works as well as the folder


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.update(format="other"), "not an mpfem packing"),
    (lambda d: d.update(version=99), "version"),
    (lambda d: d["particles"][0].update(mesh="missing.vtu"), "does not exist"),
    (lambda d: d["box"].update(max=[0, 0, 0]), "min < max"),
    (lambda d: d.update(particles=[]), "no particles"),
])
def test_broken_packing_files_are_refused(tmp_path, edit, message):
    from mpfem.mesh.primitives import box

    m = box((1, 1, 1), (1, 1, 1))
    path = write_packing(Packing([0, 0, 0], [2, 2, 2], [Particle.from_mesh(0, m)]), tmp_path / "pk")
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=message):
        read_packing(path)


def test_missing_packing_is_refused(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        read_packing(tmp_path / "nowhere")
    (tmp_path / "packing.json").write_text("{not json")
    with pytest.raises(InputError, match="not JSON"):
        read_packing(tmp_path)


class TestDefaultPacking:
    """The embedded default: 20-30 MCC granules (radius ~0.40-0.45 mm) in a 2.6-3.1 mm box,
    <= 20 k tets, initial relative density >= 0.45, no overlaps, inside the walls, < 3 MB."""

    @pytest.fixture(scope="class")
    def default(self):
        return read_packing(default_packing_path(), eager=True)

    def test_figures(self, default):
        assert 20 <= default.n_particles <= 30
        edges = default.box_max - default.box_min
        assert np.all((2.6 <= edges) & (edges <= 3.1))
        radii = np.array([p.radius for p in default.particles])
        assert 0.40 <= radii.mean() <= 0.45
        assert sum(m.n_tets for m in default.meshes()) <= 20_000
        assert default.relative_density >= 0.45
        assert default.relative_density == pytest.approx(default.solid_volume / default.box_volume, rel=1e-9)

    def test_meshes_are_valid_and_inside_the_walls(self, default):
        for m in default.meshes():
            assert np.all(m.volumes() > 0)
            assert np.all(m.points.min(axis=0) > default.box_min) and np.all(m.points.max(axis=0) < default.box_max)

    def test_no_two_granules_overlap(self, default):
        from mpfem.mesh.core import boundary_faces

        surfaces = []
        for m in default.meshes():
            tris = boundary_faces(m.tets)[0]
            surfaces.append((m.points, tris))
        _assert_apart(surfaces, 0.0)

    def test_shipped_files_are_small(self):
        size = sum(f.stat().st_size for f in default_packing_path().iterdir())
        assert size < 3 * 1024 ** 2
