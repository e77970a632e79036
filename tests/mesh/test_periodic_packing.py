"""Periodic random packings (``random_packing(periodic=True)``, ``mpfem packing --periodic``): no
overlap between any two granules' images, the own image included; whole granules reaching out
of the box; seeded reproducibility; refused densities; the packing file's flag."""

import itertools
import json

import numpy as np
import pytest

from mpfem.errors import InputError
from mpfem.mesh.geometry import crossing_pairs, winding_number
from mpfem.mesh.packing import DEFAULT_PARTICLE_GAP, mesh_packing, overlaps, random_packing
from mpfem.mesh.packing_io import read_packing, write_packing

N = 12
SEED = 3
#: Low enough for 12 granules to reach in a few seconds (they jam near 0.55).
DENSITY = 0.45


@pytest.fixture(scope="module")
def packing():
    return random_packing(N, seed=SEED, periodic=True, target_density=DENSITY)


def _image_pairs(surfaces, L, reach):
    """(i, j, shift (3,) mm) for every granule i and image j + shift of granule j (shift = s L,
    s in {-1, 0, 1}^3; i = j with s != 0: its own image) whose bounding spheres (about the mean
    vertex, through the farthest vertex) come within ``reach`` (mm), each unordered pair once:
    the others are apart by the spheres alone."""
    centre = [v.mean(axis=0) for v, _ in surfaces]
    radius = [float(np.linalg.norm(v - c, axis=1).max()) for (v, _), c in zip(surfaces, centre)]
    out = []
    for s in itertools.product((-1, 0, 1), repeat=3):
        shift = np.asarray(s, dtype=float) * L
        for i in range(len(surfaces)):
            for j in range(i, len(surfaces)):
                if i == j and (not any(s) or next(x for x in s if x) < 0):
                    continue  # itself, or its own image already met as -s
                if np.linalg.norm(centre[j] + shift - centre[i]) <= radius[i] + radius[j] + reach:
                    out.append((i, j, shift))
    return out


def test_no_two_images_overlap(packing):
    """Independent of the generator's support functions: for every pair of granules and every
    periodic image (brute force over the 27 shifts, the own image included), no surfaces cross
    and no vertex lies inside the other (generalised winding number)."""
    L = packing.box_max - packing.box_min
    pairs = _image_pairs(packing.surfaces, L, DEFAULT_PARTICLE_GAP)
    assert any(np.any(shift) for _, _, shift in pairs)  # the check does reach across the faces
    for i, j, shift in pairs:
        va, fa = packing.surfaces[i]
        vb, fb = packing.surfaces[j]
        vb = vb + shift
        v = np.vstack([va, vb])
        assert len(crossing_pairs(v, np.vstack([fa, fb + len(va)]))) == 0
        assert winding_number(va, vb, fb).max() < 0.5 and winding_number(vb, va, fa).max() < 0.5


def test_regression_support_function_clearance_over_the_images(packing):
    # the generator's own criterion (separating planes), evaluated over the images: the gap holds
    assert overlaps(packing).max() <= -DEFAULT_PARTICLE_GAP * (1 - 1e-9)


def test_centres_in_the_box_granules_whole_some_reaching_out(packing):
    """Centres are wrapped into the cell; granules keep their shape (not cut at the faces) and
    the ones near a face reach out of the box (the periodic cell places their images)."""
    c = np.array([g.center for g in packing.granules])
    assert np.all(c >= packing.box_min) and np.all(c <= packing.box_max)
    out = [np.any(v.min(axis=0) < packing.box_min) or np.any(v.max(axis=0) > packing.box_max)
           for v, _ in packing.surfaces]
    assert any(out)
    assert packing.periodic and packing.params["periodic"] is True


def test_reaches_the_requested_density_and_keeps_the_cell_limit(packing):
    box = np.prod(packing.box_max - packing.box_min)
    assert packing.relative_density == pytest.approx(packing.volumes.sum() / box, rel=1e-12)
    assert packing.relative_density >= DENSITY and not packing.jammed
    # the periodic cell needs each particle smaller than the edge less two skins (contact.periodic)
    extent = max(float((v.max(axis=0) - v.min(axis=0)).max()) for v, _ in packing.surfaces)
    assert extent < float((packing.box_max - packing.box_min).min())


def test_same_seed_same_packing_other_seed_other_packing(packing):
    again = random_packing(N, seed=SEED, periodic=True, target_density=DENSITY)
    other = random_packing(N, seed=SEED + 1, periodic=True, target_density=DENSITY)
    c = np.array([g.center for g in packing.granules])
    assert np.array_equal(c, np.array([g.center for g in again.granules]))
    assert np.array_equal(packing.box_max, again.box_max)
    assert not np.allclose(c, np.array([g.center for g in other.granules]))


def test_same_granules_as_the_wall_packing_of_the_seed(packing):
    """The granules (radii, shapes) depend on the seed only: a periodic packing and a wall
    packing of one seed hold the same particles (the side-by-side cells of docs/examples.md)."""
    walls = random_packing(N, seed=SEED, target_density=0.3)
    assert np.allclose(walls.volumes, packing.volumes, rtol=1e-12)


def test_unreachable_density_is_refused():
    # 2 granules at 0.7 need a box smaller than a granule: it would touch its own image
    with pytest.raises(InputError, match="density.*own image"):
        random_packing(2, seed=0, periodic=True, target_density=0.7)
    with pytest.raises(InputError, match="cylinder"):
        random_packing(8, seed=0, periodic=True, cylinder=(3.0, 3.0))


@pytest.mark.slow
def test_jamming_before_the_density_is_an_error():
    # 6 granules jam near 0.49 (seed 0): well below 0.7 (about 60 s)
    with pytest.raises(InputError, match="jam at relative density"):
        random_packing(6, seed=0, periodic=True, target_density=0.7)


def test_file_records_the_periodic_cell(tmp_path):
    gen = random_packing(4, seed=1, periodic=True, target_density=0.35)
    p, _ = mesh_packing(gen, workers=1)
    path = write_packing(p, tmp_path / "pk")
    assert json.loads(path.read_text())["periodic"] is True
    back = read_packing(tmp_path / "pk")
    assert back.periodic and np.allclose(back.box_max, gen.box_max)
    # meshed whole: each tet mesh keeps its granule's volume, wherever it lies
    assert np.allclose([q.volume for q in back.particles], gen.volumes, rtol=1e-9)


class TestDefaultPeriodicPacking:
    """The embedded default periodic packing (data/default_periodic_packing): at least 50 granules
    (issue 14), flagged periodic, the periodic cell's packing when none is given."""

    @pytest.fixture(scope="class")
    def default(self):
        from mpfem.mesh.packing_io import default_periodic_packing_path

        return read_packing(default_periodic_packing_path())

    def test_figures(self, default):
        assert default.n_particles >= 50 and default.periodic
        radii = np.array([p.radius for p in default.particles])
        assert 0.40 <= radii.mean() <= 0.45  # the wall default's MCC granules
        assert default.relative_density == pytest.approx(default.solid_volume / default.box_volume, rel=1e-9)
        assert default.relative_density >= 0.55  # DEFAULT_PERIODIC_DENSITY, reached

    def test_periodic_cell_uses_it_by_default(self):
        from mpfem.compaction.cell import CompactionSpec, CompactionTest

        test = CompactionTest(CompactionSpec(cell="periodic", to_density=0.6))
        assert test.packing.periodic and test.packing.n_particles >= 50
        assert not CompactionTest(CompactionSpec(to_density=0.6)).packing.periodic  # walls: the wall default

    def test_shipped_files_are_small(self):
        from mpfem.mesh.packing_io import default_periodic_packing_path

        assert sum(f.stat().st_size for f in default_periodic_packing_path().iterdir()) < 3 * 1024 ** 2

    @pytest.mark.slow
    def test_no_two_images_overlap(self, default):
        """The shipped tet meshes' boundaries, brute force over the 27 shifts (as above)."""
        from mpfem.mesh.core import boundary_faces

        surfaces = [(m.points, boundary_faces(m.tets)[0]) for m in default.meshes()]
        L = default.box_max - default.box_min
        for i, j, shift in _image_pairs(surfaces, L, 0.0):
            (va, fa), (vb, fb) = surfaces[i], surfaces[j]
            vb = vb + shift
            assert len(crossing_pairs(np.vstack([va, vb]), np.vstack([fa, fb + len(va)]))) == 0
            assert winding_number(va, vb, fb).max() < 0.5 and winding_number(vb, va, fa).max() < 0.5

    @pytest.mark.slow
    def test_regression_make_default_reproduces_it(self, default):
        import importlib

        make = importlib.import_module("mpfem.data.default_periodic_packing.make_default")
        gen = random_packing(**make.PARAMS)
        # the meshes keep the surface triangles: each tet mesh's volume is its surface's (1e-9:
        # round-off of 700-1000 tet volumes summed) and the box is the generator's, bit for bit
        assert np.array_equal(gen.box_max, default.box_max)
        assert np.allclose([p.volume for p in default.particles], gen.volumes, rtol=1e-9)
