"""The int32 index tables of the model (connectivity, node -> element CSR with 4 e + local slots,
element materials) and the hardening slopes divided once at build time: each checked against an
independent path that sums or interpolates in its own way."""

import numpy as np
import pytest

from mpfem.errors import InputError
from mpfem.material.base import J2
from mpfem.mesh.core import TetMesh
from mpfem.mesh.primitives import box
from mpfem.solver import _kernels as kernels
from mpfem.solver import model as model_module
from mpfem.solver.model import INDEX, PartInput, build_model, hardening_slopes

#: A J2 law with segments of different slopes and a slope past the table (extrapolate), MPa.
LAW = J2(1500.0, 0.35, 1.48e-9, hardening=((0.0, 45.0), (0.05, 52.0), (0.2, 60.0), (1.0, 100.0)),
         beyond_table="extrapolate", name="law")


def _two_part_model(renumber=True):
    a = box((1.0, 1.0, 1.0), (3, 3, 3))
    b = TetMesh(a.points + np.array([0.0, 0.0, 1.2]), a.tets)
    return build_model([PartInput("a", a, LAW, "tet4-anp"), PartInput("b", b, LAW, "tet4")], renumber=renumber)


def test_tables_are_int32_and_output_keeps_int64_user_numbering():
    model = _two_part_model()
    top, tab = model.topology, model.tables
    for a in (model.geometry.tets, top.node_ptr, top.node_elems, top.node_slots, tab.elem_mat, tab.hard_n):
        assert a.dtype == INDEX == np.int32
    # the slots are 4 e + local of the same CSR entries, and name the node itself
    assert np.array_equal(top.node_slots // 4, top.node_elems)
    nodes = np.repeat(np.arange(model.n_nodes), np.diff(top.node_ptr))
    assert np.array_equal(model.geometry.tets.ravel()[top.node_slots], nodes)
    # the user's connectivity (output) is int64 and the input meshes' own, renumbered or not
    for renumber in (True, False):
        m = _two_part_model(renumber)
        user = m.user_tets()
        assert user.dtype == np.int64
        a = box((1.0, 1.0, 1.0), (3, 3, 3)).tets
        assert np.array_equal(user, np.concatenate([a, a + a.max() + 1]))


def test_gather_equals_the_element_order_scatter_bit_for_bit():
    """The CSR gather over slots sums each node's element forces in ascending element order;
    a plain loop over the elements in order, scattering into the nodes (np.add.at, unbuffered,
    in index order), makes the same additions in the same order: equal to the last bit."""
    model = _two_part_model()
    rng = np.random.default_rng(3)
    m, n = model.n_elements, model.n_nodes
    fe = rng.standard_normal((m, 4, 3))
    out = np.zeros((n, 3))
    kernels.gather_nodes(model.topology.node_ptr, model.topology.node_slots, fe, out)
    ref = np.zeros((n, 3))
    np.add.at(ref, model.geometry.tets.ravel(), fe.reshape(-1, 3))
    assert np.array_equal(out, ref)


def test_slopes_reproduce_the_materials_yield_stress():
    """sig_j + h_j (eps - eps_j) with the stored slopes against J2.yield_stress (numpy interp and
    its own extrapolation) inside every segment and past the table: equal to round-off (1e-12
    relative: two different interpolation formulas)."""
    eps, sig = LAW.table()
    h = hardening_slopes(eps, sig, LAW.final_slope)
    assert h[-1] == LAW.final_slope
    assert np.array_equal(h[:-1], LAW.segment_slopes())  # the same division, the same bits
    model = _two_part_model()
    assert np.array_equal(model.tables.hard_slope[0, :eps.size], h)
    probe = np.concatenate([np.linspace(0.0, 1.0, 41)[:-1] + 1e-3, [1.0, 1.3, 2.0]])
    j = np.minimum(np.searchsorted(eps, probe, side="right") - 1, eps.size - 1)
    ours = sig[j] + h[j] * (probe - eps[j])
    assert np.allclose(ours, LAW.yield_stress(probe), rtol=1e-12, atol=0.0)


def test_a_model_beyond_the_int32_tables_is_refused(monkeypatch):
    # no model this large fits in memory, so the bound is lowered to that of a tiny mesh
    monkeypatch.setattr(model_module, "INDEX_MAX", 4 * 162 - 1)
    with pytest.raises(InputError, match="int32 index tables"):
        build_model([PartInput("a", box((1.0, 1.0, 1.0), (3, 3, 3)), LAW, "tet4-anp")])
