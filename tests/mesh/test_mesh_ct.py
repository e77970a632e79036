"""CT pipeline, end to end on synthetic scans of known granules, and its refusals of bad volumes."""

import numpy as np
import pytest

from mpfem.errors import InputError
from mpfem.mesh.ct import check_memory, read_volume, segment, split_necks, volume_to_surfaces
from mpfem.mesh.granule import random_granule
from mpfem.mesh.synthetic import synthetic_ct

R = 0.43          # mm, MCC granule radius
VOXEL = 0.036     # mm: 12 voxels per radius, a coarse but realistic CT resolution for 0.9 mm granules
#: 5 %: the issue's acceptance figure. Expected error: the blurred (sigma = 1 voxel) and denoised
#: (0.7 voxel) surface shrinks by ~sigma^2 / R = 1.5 / 12 voxel in radius on a convex granule (-3 % in
#: volume), partly offset by the Otsu level lying below the grey midpoint; the neck cut costs < 1 %.
VOLUME_TOLERANCE = 0.05
#: Centroids within one voxel: the issue's acceptance figure.
CENTROID_TOLERANCE = VOXEL


@pytest.fixture(scope="module")
def scan():
    """Five granules, 3 % rough: a touching pair, a triple in a chain (two contacts), all merged by
    the blur; plus noise of 5 % of the contrast."""
    rng = np.random.default_rng(3)
    d = 2 * R  # centre distance of two touching spheres of radius R; rough ones then overlap a bit
    centres = [[0.6, 0.6, 0.6], [0.6 + d, 0.6, 0.6], [0.6, 0.6 + d, 0.6],
               [2.2, 2.2, 2.2], [2.2 - d / np.sqrt(2), 2.2, 2.2 - d / np.sqrt(2)]]
    granules = [random_granule(rng, R, 0.03, center=c) for c in centres]
    return synthetic_ct(granules, [0, 0, 0], [2.8, 2.8, 2.8], VOXEL, seed=1)


@pytest.fixture(scope="module")
def extracted(scan):
    return volume_to_surfaces(scan.volume, scan.voxel)


def test_the_scan_merges_touching_granules(scan, extracted):
    """Precondition of the next tests: thresholding alone sees fewer bodies than granules."""
    from scipy import ndimage

    _, seg = extracted
    n_clusters = ndimage.label(seg.image > seg.threshold)[1]
    assert n_clusters == 2  # the triple-chain and the diagonal pair


def test_synthetic_ct_gives_exactly_the_known_particles(scan, extracted):
    surfaces, _ = extracted
    assert len(surfaces) == len(scan.granules)
    got = np.array([s.centroid for s in surfaces])
    match = [int(np.argmin(np.linalg.norm(scan.centroids - c, axis=1))) for c in got]
    assert sorted(match) == list(range(len(scan.granules)))  # one particle per granule
    for s, k in zip(surfaces, match):
        assert abs(s.volume / scan.volumes[k] - 1) < VOLUME_TOLERANCE
        assert np.linalg.norm(s.centroid - scan.centroids[k]) < CENTROID_TOLERANCE


def test_separated_particles_are_closed_and_do_not_overlap(extracted):
    from mpfem.mesh.geometry import crossing_pairs, winding_number

    surfaces, _ = extracted
    for i, a in enumerate(surfaces):
        for b in surfaces[i + 1:]:
            if np.linalg.norm(a.centroid - b.centroid) > 3 * R:
                continue
            v = np.vstack([a.vertices, b.vertices])
            f = np.vstack([a.faces, b.faces + len(a.vertices)])
            assert len(crossing_pairs(v, f)) == 0
            # and no vertex of a near the neck lies inside b
            near = a.vertices[np.argsort(np.linalg.norm(a.vertices - b.centroid, axis=1))[:100]]
            assert winding_number(near, b.vertices, b.faces).max() < 0.5


def test_merged_stl_body_splits_along_its_neck():
    """Two spheres of R fused at a neck (one closed surface) -> two particles of ~ (4/3) pi R^3."""
    import trimesh
    from skimage.measure import marching_cubes

    h = 0.02
    x, y = np.arange(-0.6, 1.5, h), np.arange(-0.6, 0.6, h)
    X, Y, Z = np.meshgrid(x, y, y, indexing="ij")
    d = np.minimum(np.sqrt(X ** 2 + Y ** 2 + Z ** 2), np.sqrt((X - 0.84) ** 2 + Y ** 2 + Z ** 2)) - R
    v, f, _, _ = marching_cubes(d, 0.0, spacing=(h, h, h))
    body = trimesh.Trimesh(v, f)
    trimesh.repair.fix_normals(body)
    assert body.is_watertight and body.body_count == 1 and body.volume > 0
    parts = split_necks(body)
    assert len(parts) == 2
    exact = 4 / 3 * np.pi * R ** 3  # the fused pair loses only its two small overlapping caps
    for p in parts:
        assert abs(p.volume / exact - 1) < VOLUME_TOLERANCE


def test_a_single_granule_is_not_split():
    import trimesh

    g = random_granule(np.random.default_rng(5), R, 0.05)
    v, f = g.surface(4)
    body = trimesh.Trimesh(v, f)
    assert split_necks(body) == [body]


def test_memory_bound_refuses_a_2_gb_volume_on_a_24_gb_machine():
    shape = (1260, 1260, 1260)  # 2.0e9 uint8 voxels
    with pytest.raises(InputError, match="downsample by 3"):
        check_memory(shape, available=24 * 1024 ** 3)
    assert check_memory(shape, downsample=3, available=24 * 1024 ** 3) < 12 * 1024 ** 3


def test_volume_files_read_and_downsample(tmp_path):
    vol = np.arange(8 * 8 * 8, dtype=np.uint16).reshape(8, 8, 8)
    np.save(tmp_path / "v.npy", vol)
    got, voxel = read_volume(tmp_path / "v.npy", downsample=2)
    assert voxel is None and got.shape == (4, 4, 4)
    assert got[1, 2, 3] == vol[2:4, 4:6, 6:8].mean()  # block mean
    import h5py
    import tifffile

    with h5py.File(tmp_path / "v.h5", "w") as fh:
        fh.create_dataset("scan/grey", data=vol).attrs["voxel_size"] = 0.01
    got, voxel = read_volume(tmp_path / "v.h5")
    assert voxel == 0.01 and np.array_equal(got, vol)
    tifffile.imwrite(tmp_path / "v.tif", vol)
    got, _ = read_volume(tmp_path / "v.tif")
    assert np.array_equal(got, vol)
    tifffile.imwrite(tmp_path / "z.tif", vol, compression="zlib")  # read page by page
    got, _ = read_volume(tmp_path / "z.tif")
    assert np.array_equal(got, vol)
    (tmp_path / "slices").mkdir()
    for k in range(vol.shape[0]):
        tifffile.imwrite(tmp_path / "slices" / f"s{k:03d}.tif", vol[k])
    got, _ = read_volume(tmp_path / "slices")
    assert np.array_equal(got, vol)


@pytest.mark.parametrize("make, message", [
    (lambda p: np.save(p / "a.npy", np.zeros((8, 8))), "2-D array"),
    (lambda p: (p / "a.npy").write_bytes(b"\x93NUMPY\x01\x00v\x00{'descr': '<f8', 'fortran_order': False, "
                                         b"'shape': (100, 100, 100), }" + b" " * 40 + b"\n" + b"\0" * 100), "truncated"),
    (lambda p: (p / "a.npy").write_bytes(b"GIF89a not numpy"), "truncated or not NumPy"),
    (lambda p: (p / "a.h5").write_bytes(b"not hdf5 at all"), "cannot open"),
    (lambda p: (p / "a.tif").write_bytes(b"II*\x00garbage"), "cannot read"),
    (lambda p: (p / "a.vtk").write_bytes(b"x"), "unknown volume format"),
    (lambda p: (p / "a.npy").write_bytes(b""), "empty"),
])
def test_bad_volume_files_are_refused(tmp_path, make, message):
    make(tmp_path)
    path = next(tmp_path.iterdir())
    with pytest.raises(InputError, match=message):
        read_volume(path)


def test_blank_volume_is_refused():
    with pytest.raises(InputError, match="single grey level"):
        segment(np.zeros((16, 16, 16), np.uint8), VOXEL)
    with pytest.raises(InputError, match="voxel"):
        segment(np.zeros((16, 16, 16), np.uint8), 0.0)


def test_a_2_gb_volume_file_is_refused_before_it_is_read(tmp_path):
    """A 1260^3 uint8 .npy (2.0 GB, stored sparse here) needs ~256 GB to segment at full resolution:
    refused from its header alone, with the downsample factor that would fit."""
    path = tmp_path / "big.npy"
    header = np.lib.format.header_data_from_array_1_0(np.zeros((1, 1, 1), np.uint8))
    header["shape"] = (1260, 1260, 1260)
    with open(path, "wb") as fh:
        np.lib.format.write_array_header_1_0(fh, header)
        fh.truncate(fh.tell() + 1260 ** 3)
    with pytest.raises(InputError, match=r"needs about .* GiB .* \(downsample by \d+"):
        read_volume(path)


def test_ct_stl_with_merged_contacts_splits_into_the_known_particles(scan, tmp_path):
    """The thesis's route: the scan exported as one STL (bodies merged at contacts, 1 surface per
    cluster) -> the same 5 particles, within the same 5 % of their true volumes."""
    import trimesh
    from scipy import ndimage
    from skimage.filters import threshold_otsu
    from skimage.measure import marching_cubes

    from mpfem.mesh.geometry import enclosed_volume
    from mpfem.mesh.pipeline import surfaces_from_file

    img = ndimage.gaussian_filter(scan.volume.astype(np.float32), 0.7)
    img = np.pad(img, 1, constant_values=img.min())
    v, f, _, _ = marching_cubes(img, threshold_otsu(img), spacing=(scan.voxel,) * 3)
    body = trimesh.Trimesh(v[:, ::-1] - 0.5 * scan.voxel, f)
    trimesh.repair.fix_normals(body)
    assert body.body_count == 2
    body.export(tmp_path / "scan.stl")
    surfaces, *_ = surfaces_from_file(tmp_path / "scan.stl")
    assert len(surfaces) == len(scan.granules)
    for vv, ff in surfaces:
        k = int(np.argmin(np.linalg.norm(scan.centroids - vv.mean(axis=0), axis=1)))
        assert abs(enclosed_volume(vv, ff) / scan.volumes[k] - 1) < VOLUME_TOLERANCE


@pytest.mark.slow
def test_default_packing_survives_the_ct_round_trip(tmp_path):
    """The 27 default granules rendered as a scan (voxel 0.03 mm, 14 per radius) -> 27 particles,
    every volume within 5 % and centroid within a voxel (the default packing's gaps are 0.005 mm,
    far below a voxel, so every contact is merged in the scan)."""
    import importlib.util

    from mpfem.mesh.packing import random_packing
    from mpfem.mesh.packing_io import default_packing_path

    spec = importlib.util.spec_from_file_location("make_default", default_packing_path() / "make_default.py")
    make_default = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_default)
    g = random_packing(**make_default.PARAMS)
    scan = synthetic_ct(g.granules, g.box_min, g.box_max, 0.03, seed=1)
    surfaces, _ = volume_to_surfaces(scan.volume, scan.voxel)
    assert len(surfaces) == len(g.granules)
    for s in surfaces:
        k = int(np.argmin(np.linalg.norm(scan.centroids - s.centroid, axis=1)))
        assert abs(s.volume / scan.volumes[k] - 1) < VOLUME_TOLERANCE
        assert np.linalg.norm(s.centroid - scan.centroids[k]) < scan.voxel


def test_segmentation_memory_stays_within_its_stated_bound():
    """Worst case for memory: one connected cluster spanning the whole volume (a 3 x 3 x 3 lattice
    of touching spheres, merged at all 54 contacts). The tracemalloc peak of ``segment`` per voxel
    must stay below ``SEGMENT_BYTES_PER_VOXEL``, less the 4 B/voxel float32 input the caller holds;
    and the lattice must come apart into its 27 spheres."""
    import tracemalloc

    from scipy import ndimage

    from mpfem.mesh.ct import SEGMENT_BYTES_PER_VOXEL
    from mpfem.mesh.granule import Granule

    r, voxel = 0.3, 0.03
    centres = [(np.array(ijk) + 0.5) * 2 * r + 0.05 for ijk in np.ndindex(3, 3, 3)]
    spheres = [Granule(c, r, np.zeros((0, 3)), np.zeros(0, int), np.zeros(0)) for c in centres]
    scan = synthetic_ct(spheres, [0, 0, 0], [6 * r + 0.1] * 3, voxel, seed=2, supersample=2)
    volume = scan.volume.astype(np.float32)
    tracemalloc.start()
    try:
        seg = segment(volume, voxel)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert ndimage.label(seg.image > seg.threshold)[1] == 1  # one cluster: the worst case
    assert seg.n_particles == 27
    assert peak / volume.size < SEGMENT_BYTES_PER_VOXEL - 4
