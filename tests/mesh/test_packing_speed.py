"""Packing generation at scale (issue 15): the numba overlap kernel gives the NumPy expressions'
bits, so the generator still makes the shipped default packing; template meshing keeps each
granule's surface node for node and the meshes' statistics of per-granule gmsh meshing."""

from pathlib import Path

import numpy as np
import pytest

from mpfem.mesh import packing as P
from mpfem.mesh._packing_kernels import NO_TABLES, pair_overlaps, support_tables
from mpfem.mesh.core import boundary_faces

DEFAULT_PACKING = Path(P.__file__).resolve().parents[1] / "data" / "default_packing"


def _numpy_overlaps(c, rel, i, j, shift, gap):
    """The expressions the kernel replaced (packing._pair_overlaps before issue 15), the reference."""
    d = c[j] + shift - c[i]
    dist = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
    u = d / dist[:, None]
    vi = rel[i, np.einsum("pvk,pk->pv", rel[i], u).argmax(axis=1)]
    vj = rel[j, np.einsum("pvk,pk->pv", rel[j], -u).argmax(axis=1)]
    w = vi - vj
    wu = np.einsum("pk,pk->p", w, u)
    o = wu + gap - dist
    return o, (w - wu[:, None] * u) / dist[:, None] - u


@pytest.fixture(scope="module")
def small():
    return P.random_packing(16, seed=3, target_density=0.3)


def _centred(gen):
    c = np.array([g.center for g in gen.granules])
    rel = np.stack([v - c[k] for k, (v, _) in enumerate(gen.surfaces)])
    return c, rel, np.linalg.norm(rel, axis=2).max(axis=1)


@pytest.mark.parametrize("periodic", [False, True])
@pytest.mark.parametrize("climb", [False, True])
def test_overlap_kernel_has_the_numpy_bits(small, periodic, climb):
    """Every vertex tested, or the climb over each granule's hull (the generator's way): the
    NumPy expressions' overlaps and gradients, bit for bit."""
    c, rel, bound = _centred(small)
    # pushed together so that pairs overlap (o > 0) as well as not
    c = c * 0.8
    cell = 0.8 * (small.box_max - small.box_min) if periodic else None
    i, j, shift = P._candidate_pairs(c, bound, 0.01, cell)
    assert len(i) > 10
    tables = support_tables(rel) if climb else NO_TABLES
    o, grad = pair_overlaps(c, rel, i, j, shift, 0.01, True, *tables)
    o_ref, grad_ref = _numpy_overlaps(c, rel, i, j, shift, 0.01)
    assert np.any(o > 0) and np.any(o < 0)
    assert np.array_equal(o, o_ref) and np.array_equal(grad, grad_ref)  # bit for bit


def test_hull_climb_finds_the_support_vertex_in_every_direction(small):
    """The climb's vertex maximises v . u over all the granule's vertices (brute force) for
    20,000 random directions per granule, ties included (the same index)."""
    _, rel, _ = _centred(small)
    tables = support_tables(rel)
    rng = np.random.default_rng(0)
    n = len(rel)
    u = rng.normal(size=(20_000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    for k in range(n):
        # pairs (k, k) at distance 1 along u give o = h_k(u) + h_k(-u) + gap - 1: both vertices used
        c = np.zeros((1, 3))
        i = np.zeros(len(u), dtype=np.int64)
        o_climb, g_climb = pair_overlaps(c, rel[k:k + 1], i, i, u, 0.0, True, tables[0][k:k + 1], tables[1][k:k + 1])
        o_all, g_all = pair_overlaps(c, rel[k:k + 1], i, i, u, 0.0, True, *NO_TABLES)
        assert np.array_equal(o_climb, o_all) and np.array_equal(g_climb, g_all)  # the same vertices


def test_overlap_gradient_is_the_derivative(small):
    """do/dc_j against central differences of o (the support vertices fixed within the step)."""
    c, rel, bound = _centred(small)
    c = c * 0.8
    i, j, shift = P._candidate_pairs(c, bound, 0.01)
    o, grad = pair_overlaps(c, rel, i, j, shift, 0.01, True, *NO_TABLES)
    h = 1e-7  # mm: the maximisers do not switch over it; the error is O(h^2 / d) ~ 1e-14
    for p in range(min(len(i), 12)):
        for k in range(3):
            cp, cm = c.copy(), c.copy()
            cp[j[p], k] += h
            cm[j[p], k] -= h
            one = (i[p:p + 1], j[p:p + 1], shift[p:p + 1], 0.01, False, *NO_TABLES)
            fd = (pair_overlaps(cp, rel, *one)[0][0] - pair_overlaps(cm, rel, *one)[0][0]) / (2 * h)
            assert fd == pytest.approx(grad[p, k], abs=1e-6)


def test_generator_still_makes_the_shipped_default_packing():
    """random_packing with make_default.py's parameters gives the shipped packing's box and
    surfaces (stored as float32 STL: within 1e-6 mm, measured 1.2e-7)."""
    from mpfem.data.default_packing.make_default import PARAMS
    from mpfem.mesh.packing_io import read_packing

    shipped = read_packing(DEFAULT_PACKING)
    gen = P.random_packing(**PARAMS)
    assert np.allclose(gen.box_max, shipped.box_max, rtol=1e-12, atol=0)
    for k, p in enumerate(shipped.particles):
        v, _ = p.surface
        assert np.abs(np.sort(v, axis=0) - np.sort(gen.surfaces[k][0], axis=0)).max() < 1e-6


@pytest.fixture(scope="module")
def both(small):
    return {mode: P.mesh_packing(small, workers=1, mesh=mode)[1] for mode in P.PACKING_MESHES}


def test_template_meshes_keep_every_granule_surface(small, both):
    """Boundary of each mapped mesh = the granule's checked surface, vertex for vertex (so
    non-overlap carries over exactly), and its volume is the surface's (divergence theorem)."""
    for k, m in enumerate(both["template"]):
        verts, faces = small.surfaces[k]
        tris, _ = boundary_faces(m.mesh.tets)
        assert len(tris) == len(faces)
        got = {tuple(sorted(map(tuple, m.mesh.points[t]))) for t in tris}
        want = {tuple(sorted(map(tuple, verts[f]))) for f in faces}
        assert got == want  # exact coordinates
        assert m.volume_change == pytest.approx(0.0, abs=1e-12)
        assert np.all(m.mesh.volumes() > 0)


def test_template_meshes_have_the_statistics_of_per_granule_gmsh(both):
    """Measured on this packing (16 granules, 320 faces each): tets per granule 713 against 702,
    mean radius ratio 0.825 against 0.835, worst 0.45 against 0.40. Tolerances: 5 % on the count
    and 3 % on the mean quality (gmsh's own spread between granules is 4 %), the worst element
    no more than 20 % below gmsh's."""
    stats = {}
    for mode, meshed in both.items():
        stats[mode] = (np.mean([m.mesh.n_tets for m in meshed]),
                       np.mean([m.quality.mean_radius_ratio for m in meshed]),
                       min(m.quality.min_radius_ratio for m in meshed))
    (nt, qt, wt), (ne, qe, we) = stats["template"], stats["each"]
    assert nt == pytest.approx(ne, rel=0.05)
    assert qt == pytest.approx(qe, rel=0.03)
    assert wt >= 0.8 * we


def test_unknown_packing_mesh_is_refused(small):
    from mpfem.errors import InputError

    with pytest.raises(InputError, match="unknown packing mesh"):
        P.mesh_packing(small, mesh="voxel")
