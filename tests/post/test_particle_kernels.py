"""The per-particle sums of ``post.particles`` (one numba pass each, ``post._kernels``) against
the numpy expressions they replaced (another code path, kept here): ``np.bincount`` of the
element volumes times the element centroids ``x[tets].mean(axis=1)``, the stresses and eqps,
and of the triangle areas ``0.5 |(p1 - p0) x (p2 - p0)|``. Exact: the kernels add the same
rounded products in np.bincount's order, so the history's particle rows keep their bits.
Random elements over 30 parts with magnitudes spread over six decades (round-off shows), a
part without elements, and the calls without stress and eqps.
"""

import numpy as np

from mpfem.post.particles import particle_measures, surface_areas

PARTS = 30
ELEMENTS = 20_000
TRIANGLES = 8_000
NODES = 3_000


def _numpy_measures(x, tets, part, n, stress, eqps, v):
    vol = np.bincount(part, weights=v, minlength=n)
    safe = np.where(vol > 0, vol, 1.0)
    c = x[tets].mean(axis=1)
    centroid = np.stack([np.bincount(part, weights=v * c[:, i], minlength=n) for i in range(3)], axis=1) / safe[:, None]
    avg = np.stack([np.bincount(part, weights=v * stress[:, i], minlength=n) for i in range(6)], axis=1) / safe[:, None]
    return {"volume": vol, "centroid": centroid, "stress": avg,
            "equivalent_plastic_strain": np.bincount(part, weights=v * eqps, minlength=n) / safe}


def test_particle_sums_have_the_bits_of_the_numpy_bincounts():
    rng = np.random.default_rng(5)
    x = rng.normal(size=(NODES, 3)) * 10.0 ** rng.integers(-3, 3, size=(NODES, 1))
    tets = rng.integers(0, NODES, size=(ELEMENTS, 4)).astype(np.int32)
    part = rng.integers(0, PARTS - 1, size=ELEMENTS).astype(np.int32)  # the last part has no element
    stress = rng.normal(size=(ELEMENTS, 6)) * 10.0 ** rng.integers(-2, 4, size=(ELEMENTS, 1))
    eqps = rng.random(ELEMENTS)
    v = rng.random(ELEMENTS) * 1e-3
    got = particle_measures(x, tets, part, PARTS, stress, eqps, v)
    want = _numpy_measures(x, tets, part, PARTS, stress, eqps, v)
    for key, value in want.items():
        assert got[key].tobytes() == value.tobytes(), key
    bare = particle_measures(x, tets, part, PARTS, element_volume=v)
    assert sorted(bare) == ["centroid", "volume"]
    assert bare["centroid"].tobytes() == want["centroid"].tobytes()


def test_surface_areas_have_the_bits_of_the_numpy_expression():
    rng = np.random.default_rng(6)
    x = rng.normal(size=(NODES, 3)) * 10.0 ** rng.integers(-3, 3, size=(NODES, 1))
    tris = rng.integers(0, NODES, size=(TRIANGLES, 3))
    part = rng.integers(0, PARTS, size=TRIANGLES)
    p = x[tris]
    a = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    want = np.bincount(part, weights=a, minlength=PARTS)
    assert surface_areas(x, tris, part, PARTS).tobytes() == want.tobytes()
