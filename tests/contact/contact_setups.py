"""Small two-part set-ups shared by the contact tests (coarse meshes: seconds, not minutes)."""

from mpfem.material.base import Elastic
from mpfem.mesh.primitives import box
from mpfem.solver.model import PartInput, build_model

#: The thesis granule material (mm, N, MPa, t/mm^3).
MCC = Elastic(1500.0, 0.35, 1.48e-9, name="mcc")
RADIUS = 0.45


def colliding_spheres(meshes, speed=2000.0, element="tet4"):
    """Model of two spheres flying at each other at +-speed (mm/s) along z (slightly off-centre,
    so that the contact is oblique and the surfaces slide)."""
    a, b = meshes
    return build_model([PartInput("a", a, MCC, element, velocity=(0.0, 0.0, speed)),
                        PartInput("b", b, MCC, element, velocity=(0.0, 0.0, -speed))])


def stacked_blocks(divisions=4, base_divisions=None, gap=0.0, offset=0.0):
    """A 1 x 1 x 0.5 mm block above a 2 x 2 x 0.5 mm base (top face at z = 0.5), gap mm apart,
    shifted by ``offset`` mm in x and y (e.g. half a base cell, so that no base node lies on
    the block's side planes)."""
    n = divisions
    nb = base_divisions or 2 * n
    base = box((2.0, 2.0, 0.5), (nb, nb, max(1, nb // 4)), origin=(-1.0, -1.0, 0.0))
    block = box((1.0, 1.0, 0.5), (n, n, max(1, n // 2)), origin=(-0.5 + offset, -0.5 + offset, 0.5 + gap))
    return base, block


def momentum(model, state):
    return (model.masses.mass[:, None] * state.v).sum(axis=0)


def centroid(model, state, part):
    p = model.parts[model.part_index(part)]
    sl = slice(p.node_start, p.node_stop)
    w = model.masses.mass[sl]
    return (w[:, None] * state.x[sl]).sum(axis=0) / w.sum()


def pair_kernel(x, tris, tri_part, slave, v=None, dt=0.0, k=1000.0, mu=0.0, tau_max=0.0, area=1.0, hist=None):
    """Run the narrow-phase kernel for one slave node (index ``slave`` of x) against every
    triangle of ``tris`` (parts ``tri_part``) as candidates; k (N/mm) on every facet and the
    node. Returns a dict of the slot buffers (one slot per other part, parts in increasing
    order) and the slot layout."""
    import numpy as np

    from mpfem.contact import _kernels as CK
    from mpfem.contact.penalty import (HISTORY_COLUMNS, MASTER_RECORD_COLUMNS, MASTER_RECORD_NODES, _edge_neighbours,
                                       _vertex_triangles, part_members)
    from mpfem.contact.search import group_by_part

    tris = np.asarray(tris, dtype=np.int64)
    tri_part = np.asarray(tri_part, dtype=np.int64)
    x = np.ascontiguousarray(x, dtype=np.float64)
    v = np.zeros_like(x) if v is None else np.ascontiguousarray(v, dtype=np.float64)
    slot_ptr, slot_part, slot_cand_ptr, cand = group_by_part(np.array([0, tris.shape[0]]),
                                                             np.arange(tris.shape[0]), tri_part)
    n = slot_part.size
    vt_ptr, vt_tri = _vertex_triangles(tris, x.shape[0])
    hist = np.zeros((n, HISTORY_COLUMNS)) if hist is None else hist
    out = {"p_near": np.full(n, -1), "p_tri": np.full(n, -1), "p_w": np.zeros((n, 3)), "p_f": np.zeros((n, 3)), "p_fn": np.zeros(n),
           "p_g": np.zeros(n), "p_k": np.zeros(n), "p_e": np.zeros(n), "p_d": np.zeros(n), "p_dw": np.zeros(n)}
    slave_part = int(tri_part.max()) + 1  # a part of its own, apart from every facet's
    part_master_ptr, master_pos = CK.master_order(slot_part, slave_part + 1)
    m_node, m_val = np.full((n, MASTER_RECORD_NODES), -1, dtype=np.int32), np.zeros((n, MASTER_RECORD_COLUMNS))
    CK.pair_forces(np.array([slave]), x, v, dt, tris, _edge_neighbours(tris), tris, vt_ptr, vt_tri, slot_ptr,
                   slot_cand_ptr, cand, tris[cand].astype(np.int32), np.full(tris.shape[0], k), np.array([k]), mu, tau_max, np.array([area]),
                   0.0, 0.0, hist, *out.values(), np.zeros(0), np.zeros(1, dtype=np.int64), slot_part,
                   np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros((0, 3)), np.zeros(0, dtype=np.int8), 0.0,
                   master_pos, m_node, m_val)
    force = np.zeros_like(x)
    row = np.zeros(x.shape[0])  # slave index 0 and facet node ids share it here: forces only
    members = part_members(np.array([slave_part]), slave_part + 1)
    lists = CK.part_slot_lists(slot_ptr, slot_part, np.array([slave_part]), slave_part + 1)
    node_slave = np.arange(x.shape[0], dtype=np.int32)  # the rows by node id here (above)
    CK.scatter(np.array([slave]), node_slave, np.ones(tris.shape[0]), *members, *lists, part_master_ptr, m_node, m_val,
               out["p_near"], out["p_tri"], out["p_f"], out["p_g"], out["p_k"], out["p_e"], out["p_d"], out["p_dw"],
               force, row, np.zeros(x.shape[0]))
    out.update(slot_part=slot_part, hist=hist, force=force)
    return out
