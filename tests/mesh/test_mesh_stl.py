"""Broken STL inputs are repaired or refused with a clear InputError, never a crash or a silent
bad mesh; decimation keeps the volume; multi-body files split into particles."""

import numpy as np
import pytest

from mpfem.errors import InputError
from mpfem.mesh.geometry import enclosed_volume
from mpfem.mesh.stl import check_closed, decimate, load_stl, split_bodies
from mesh_helpers import icosphere, write_stl

R = 0.45
LEVEL = 3
POLY_VOLUME = enclosed_volume(*icosphere(LEVEL, R))
EXACT = 1e-6  # relative: STL stores float32 (7 digits); re-indexing or re-orienting triangles keeps the volume to that


def test_clean_sphere_loads_unchanged(sphere_stl):
    mesh, report = load_stl(sphere_stl)
    assert not report.changed
    assert abs(check_closed(mesh) / POLY_VOLUME - 1) < EXACT


def test_triangle_soup_vertices_are_merged(tmp_path):
    # STL stores every triangle with its own three vertices: 3 x 1280 corners for 642 vertices
    v, f = icosphere(LEVEL, R)
    mesh, report = load_stl(write_stl(tmp_path / "s.stl", v, f))
    assert report.merged_vertices == 3 * len(f) - len(v)
    assert len(mesh.vertices) == len(v)


def test_flipped_faces_are_turned_back(tmp_path):
    v, f = icosphere(LEVEL, R)
    f = f.copy()
    rng = np.random.default_rng(0)
    flip = rng.choice(len(f), 100, replace=False)
    f[flip] = f[flip, ::-1]
    mesh, report = load_stl(write_stl(tmp_path / "s.stl", v, f))
    assert report.flipped_faces == 100 or report.flipped_faces == len(f) - 100
    assert abs(check_closed(mesh) / POLY_VOLUME - 1) < EXACT


def test_inside_out_surface_is_inverted(tmp_path):
    v, f = icosphere(LEVEL, R)
    mesh, report = load_stl(write_stl(tmp_path / "s.stl", v, f[:, ::-1]))
    assert report.inverted
    assert abs(check_closed(mesh) / POLY_VOLUME - 1) < EXACT


def test_small_hole_is_filled_and_the_volume_nearly_kept(tmp_path):
    v, f = icosphere(LEVEL, R)
    mesh, report = load_stl(write_stl(tmp_path / "s.stl", v, f[3:]))  # three triangles missing
    assert report.holes_filled >= 1
    # the fan patch replaces <= 3 triangles of area ~ (0.06 R)^2 each: volume change < 0.1 %
    assert abs(check_closed(mesh) / POLY_VOLUME - 1) < 1e-3


def test_large_hole_is_refused_with_its_size(tmp_path):
    v, f = icosphere(LEVEL, R)
    cap = v[f].mean(axis=1)[:, 2] > 0.6 * R  # remove a polar cap
    with pytest.raises(InputError, match=r"open boundary of \d+ edges"):
        mesh, _ = load_stl(write_stl(tmp_path / "s.stl", v, f[~cap]))
        check_closed(mesh)


def test_duplicate_and_degenerate_triangles_are_dropped(tmp_path):
    v, f = icosphere(LEVEL, R)
    bad = np.vstack([f, f[:5], [[0, 0, 1]]])
    mesh, report = load_stl(write_stl(tmp_path / "s.stl", v, bad))
    assert report.duplicate_faces == 5 and report.degenerate_faces == 1
    assert abs(check_closed(mesh) / POLY_VOLUME - 1) < EXACT


@pytest.mark.parametrize("content, message", [
    (b"", "empty"),
    (b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4, "not an STL"),
    (b"hello, this is a text file\n" * 10, "not an STL"),
    (b"solid empty\nendsolid empty\n", "no facets"),
])
def test_files_that_are_not_stl_are_refused(tmp_path, content, message):
    path = tmp_path / "bad.stl"
    path.write_bytes(content)
    with pytest.raises(InputError, match=message):
        load_stl(path)


def test_truncated_binary_stl_is_refused(sphere_stl, tmp_path):
    data = sphere_stl.read_bytes()
    path = tmp_path / "cut.stl"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="truncated"):
        load_stl(path)


def test_zero_volume_shell_is_refused(tmp_path):
    # a sphere squashed flat (z scaled by 1e-7): closed and manifold, but it encloses nothing
    v, f = icosphere(LEVEL, R)
    v = v * [1.0, 1.0, 1e-7]
    with pytest.raises(InputError, match="zero volume"):
        mesh, _ = load_stl(write_stl(tmp_path / "flat.stl", v, f))
        check_closed(mesh)


def test_overlapping_bodies_are_refused(tmp_path):
    a, b = icosphere(LEVEL, R), icosphere(LEVEL, R, [1.5 * R, 0.1 * R, 0.05 * R])
    v = np.vstack([a[0], b[0]])
    f = np.vstack([a[1], b[1] + len(a[0])])
    mesh, _ = load_stl(write_stl(tmp_path / "two.stl", v, f))
    with pytest.raises(InputError, match="overlap"):
        check_closed(mesh)


def test_multibody_file_splits_into_particles_and_drops_cavities(tmp_path):
    centres = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
    parts = [icosphere(2, R, c) for c in centres] + [icosphere(2, 0.3 * R)]  # a cavity in particle 0
    parts[-1] = (parts[-1][0], parts[-1][1][:, ::-1])
    v = np.vstack([p[0] for p in parts])
    offsets = np.cumsum([0] + [len(p[0]) for p in parts[:-1]])
    f = np.vstack([p[1] + o for p, o in zip(parts, offsets)])
    mesh, _ = load_stl(write_stl(tmp_path / "pack.stl", v, f))
    bodies, cavities = split_bodies(mesh)
    assert len(bodies) == 3 and cavities == 1
    got = np.sort([b.vertices.mean(axis=0) @ [1, 2, 0] for b in bodies])
    assert np.allclose(got, np.sort([c[0] + 2 * c[1] for c in centres]), atol=1e-9)


def test_decimation_keeps_volume_within_tolerance():
    import trimesh

    v, f = icosphere(5, R)  # 20 480 faces, like the thesis's decimated CT particles
    out, dv = decimate(trimesh.Trimesh(v, f), 2000)
    assert len(out.faces) <= 2000 * 1.01 and out.is_watertight
    # quadric decimation of the sphere to 2000 faces loses 0.2 % (the coarser inscribed polyhedron)
    assert abs(dv) < 0.01
    with pytest.raises(InputError, match="volume by"):
        decimate(trimesh.Trimesh(v, f), 60, volume_tolerance=0.001)


def test_ascii_stl_reads_like_binary(tmp_path):
    v, f = icosphere(2, R)
    lines = ["solid ball"]
    for t in v[f]:
        lines += ["facet normal 0 0 0", " outer loop"] + [f"  vertex {x:.9g} {y:.9g} {z:.9g}" for x, y, z in t] \
            + [" endloop", "endfacet"]
    (tmp_path / "a.stl").write_text("\n".join(lines + ["endsolid ball"]) + "\n")
    mesh, _ = load_stl(tmp_path / "a.stl")
    assert abs(check_closed(mesh) / enclosed_volume(v, f) - 1) < EXACT
