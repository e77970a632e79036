"""The penalty increment's numba kernels (``add_springs``, ``spring_increment``) give the same
bits as the numpy expression they replaced (issue 15: the increment refresh off the hot path)."""

from __future__ import annotations

import numpy as np
import pytest

from mpfem.solver import _kernels as kernels

#: The solver's default dt_safety (the margin divided out on mass-spring-only nodes).
DT_SAFETY = 0.9


def _numpy_increment(k_static, nodes, k, dt_node, mass, flags):
    """The former ``penalty_increment`` body: np.add.at, then 2 / sqrt((2/dt)^2 + k/m) on the
    nodes with springs (another code path, same arithmetic per node)."""
    k_row = k_static.copy()
    np.add.at(k_row, nodes, k)
    nz = np.flatnonzero(k_row)
    if nz.size == 0:
        return k_row, np.inf
    d = 2.0 / np.sqrt((2.0 / dt_node[nz]) ** 2 + k_row[nz] / mass[nz])
    if flags is not None:
        d = np.where(flags[nz], d, d / DT_SAFETY)
    return k_row, float(d.min())


@pytest.mark.parametrize("seed", range(40))
def test_spring_increment_has_the_numpy_bits(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 2000))
    k_static = np.where(rng.random(n) < 0.5, 0.0, rng.random(n) * 10 ** rng.uniform(-3, 6, n))
    dt_node = 10 ** rng.uniform(-9, -6, n)
    mass = 10 ** rng.uniform(-9, -3, n)
    nodes = rng.integers(0, n, int(rng.integers(0, 2 * n)))  # repeated nodes too (np.add.at sums them)
    k = rng.random(nodes.size) * 10 ** rng.uniform(-3, 6, nodes.size)
    flags = rng.random(n) < 0.5 if seed % 2 else None
    ref_row, ref = _numpy_increment(k_static, nodes, k, dt_node, mass, flags)
    k_row = k_static.copy()
    kernels.add_springs(k_row, nodes.astype(np.int64), k)
    got = kernels.spring_increment(k_row, dt_node, mass, flags if flags is not None else np.zeros(0, dtype=bool),
                                   DT_SAFETY)
    assert np.array_equal(k_row, ref_row)
    assert got == ref  # exact: the same operations per node, and a minimum does not depend on order
