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


#: Roundings by which one element's term differs between the two paths of the J2 test below
#: (tau' / J x v against tau' V0 with J = v / V0; the mean part the same product): at most 8.
TERM_ROUNDINGS = 8


def test_j2_sums_from_the_state_equal_the_element_stress_sums_to_round_off():
    """``ParticleSums.add_j2`` (V0 tau' + v p_e per particle, from a J2 group's state) against
    ``particle_measures`` of the element Cauchy stresses sigma_e = tau'_e / J_e + p_e I built
    in numpy (another code path), J_e = v_e / V0_e: two groups, tet4-anp (p_e the mean of four
    nodal pressures) and plain (p_e = K ln J / J, two materials), random state over six
    decades, one element of one part inverted (v < 0: its part's stress is NaN on both paths).
    Volume, centroid and eqps are the same products in the same order (bitwise); the stress
    within the recursive-summation bound eps (n_p + TERM_ROUNDINGS) max_e |sigma_e| of each part."""
    from mpfem.post.particles import ParticleSums

    rng = np.random.default_rng(7)
    x = rng.normal(size=(NODES, 3))
    tets = rng.integers(0, NODES, size=(ELEMENTS, 4))
    part = np.sort(rng.integers(0, PARTS - 1, size=ELEMENTS))  # the last part has no element
    v0 = rng.random(ELEMENTS) * 1e-3 + 1e-4
    v = v0 * (0.5 + rng.random(ELEMENTS))
    v[123] = -v[123]  # an inverted element
    tau = rng.normal(size=(ELEMENTS, 8)) * 10.0 ** rng.integers(-2, 4, size=(ELEMENTS, 1))
    tau[:, 6] = rng.random(ELEMENTS)  # eqps
    pressure = rng.normal(size=NODES) * 100.0
    elem_mat = rng.integers(0, 2, size=ELEMENTS).astype(np.int32)
    mat_K = np.array([1.6e5, 7.0e4])
    half = ELEMENTS // 2
    sums = ParticleSums(PARTS)
    sums.add_j2(0, half, x, tets, part, v, v0, tau[:half], 6, (elem_mat, mat_K), pressure)
    sums.add_j2(half, ELEMENTS, x, tets, part, v, v0, tau[half:], 6, (elem_mat, mat_K), None)
    got = sums.measures()

    J = v / v0
    with np.errstate(invalid="ignore"):
        plain = mat_K[elem_mat] * np.log(J) / J
    nodal = 0.25 * (((pressure[tets[:, 0]] + pressure[tets[:, 1]]) + pressure[tets[:, 2]]) + pressure[tets[:, 3]])
    p = np.where(np.arange(ELEMENTS) < half, nodal, plain)
    sigma = tau[:, :6] / J[:, None]
    sigma[:, :3] += p[:, None]
    sigma[v <= 0] = np.nan
    want = particle_measures(x, tets, part, PARTS, sigma, tau[:, 6], v)
    for key in ("volume", "centroid", "equivalent_plastic_strain"):
        assert got[key].tobytes() == want[key].tobytes(), key
    bad = part[123]
    assert np.all(np.isnan(got["stress"][bad])) and np.all(np.isnan(want["stress"][bad]))
    ok = np.arange(PARTS) != bad
    n_p = np.bincount(part, minlength=PARTS)
    scale = np.zeros(PARTS)
    np.fmax.at(scale, part, np.abs(sigma).max(axis=1))
    bound = np.finfo(float).eps * (n_p + TERM_ROUNDINGS) * scale
    assert np.all(np.abs(got["stress"][ok] - want["stress"][ok]) <= bound[ok, None])
    assert np.all(got["stress"][-1] == 0.0)  # the part without elements
