"""The parallel contact passes of session 7 (``scatter`` part-parallel, ``part_motion``
part-parallel, ``max_displacement2`` and ``grow_masses`` block-parallel) against plain Python
loops that do what the serial kernels before them did, in their order: the same bits, and the
same bits on 1 and 2 threads.

Why bits and not a tolerance: each parallel pass is built so that every output receives the
additions of the serial pass in the serial pass's order (``mpfem.contact._kernels``,
"Determinism"), so that no run's result moves; equality is the claim, exact.

The set-up is synthetic and adversarial for the ordering: parts whose nodes are interleaved in
the numbering (a part's nodes are not contiguous), nodes in many slots on both sides, random
values everywhere (the forces start from random values too, so that the order of the additions
shows in the last bit).
"""

import numba
import numpy as np
import pytest

from mpfem.contact import _kernels as CK
from mpfem.contact.penalty import (MASTER_RECORD_COLUMNS, MASTER_RECORD_NODES, MASTER_RECORD_STATE, ParticleContact,
                                   part_members)
from mpfem.solver.contact_mass import grow_masses, grow_scratch, no_rows

from contact_setups import colliding_spheres


def _two_threads():
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs 2 numba threads")


def _on_threads(threads, fn, *args):
    """fn(*copies of args) on ``threads`` numba threads; returns (result, the copied args)."""
    args = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        out = fn(*args)
    finally:
        numba.set_num_threads(before)
    return out, args


def _slots(seed=5, parts=7, nodes=900, facets_per_part=60):
    """A random slot layout and pair buffers (module docstring). Returns the scatter's arguments
    and the slave part of each slave."""
    rng = np.random.default_rng(seed)
    node_part = rng.integers(0, parts, size=nodes)  # interleaved numbering
    tris = []
    tri_part = []
    for p in range(parts):
        mine = np.flatnonzero(node_part == p)
        for _ in range(facets_per_part):
            tris.append(rng.choice(mine, size=3, replace=False))
            tri_part.append(p)
    tris = np.array(tris, dtype=np.int64)
    tri_part = np.array(tri_part, dtype=np.int64)
    slaves, inverse = np.unique(tris, return_inverse=True)
    tri_local = inverse.reshape(-1, 3).astype(np.int64)
    slave_part = node_part[slaves].astype(np.int64)
    s = slaves.size
    slot_ptr = np.zeros(s + 1, dtype=np.int64)
    slot_part = []
    for i in range(s):
        others = np.setdiff1d(np.arange(parts), [slave_part[i]])
        mine = np.sort(rng.choice(others, size=rng.integers(0, 4), replace=False))
        slot_part.extend(mine.tolist())
        slot_ptr[i + 1] = slot_ptr[i] + mine.size
    slot_part = np.array(slot_part, dtype=np.int64)
    n = slot_part.size
    p_near = np.array([rng.choice(np.flatnonzero(tri_part == q)) for q in slot_part], dtype=np.int64)
    p_near[rng.random(n) < 0.2] = -1
    p_tri = np.where(rng.random(n) < 0.6, p_near, -1)
    w = rng.random((n, 3)) + 0.01
    p_w = w / w.sum(axis=1, keepdims=True)
    buffers = {"p_near": p_near, "p_tri": p_tri, "p_w": p_w, "p_f": rng.normal(size=(n, 3)), "p_g": rng.normal(size=n),
               "p_k": rng.random(n) * 1e3, "p_e": rng.random(n), "p_d": rng.random(n), "p_dw": rng.normal(size=n)}
    node_slave = np.full(nodes, -1, dtype=np.int32)
    node_slave[slaves] = np.arange(s, dtype=np.int32)
    head = (slaves.astype(np.int64), node_slave, rng.random(tris.shape[0]) + 0.1)  # slaves, node_slave, tri_size
    tail = (rng.normal(size=(nodes, 3)), np.zeros(s), rng.random(s) * 4e3)  # force, row, row_used
    args = scatter_args(head, tris, part_members(slave_part, parts),
                        CK.part_slot_lists(slot_ptr, slot_part, slave_part, parts), slot_part, parts, buffers, tail)
    serial = (head[0], tris, tri_local, head[2], slot_ptr, *buffers.values(), *tail)
    return args, serial


def scatter_args(head, tris, members, lists, slot_part, parts, b, tail):
    """The scatter's arguments: its master records made from the slot buffers b (what
    ``pair_forces`` writes beside them, ``CK.master_records``)."""
    n = slot_part.size
    part_master_ptr, master_pos = CK.master_order(slot_part, parts)
    m_node = np.full((n, MASTER_RECORD_NODES), -7, dtype=np.int32)
    m_val = np.full((n, MASTER_RECORD_COLUMNS), np.nan)
    CK.master_records(master_pos, tris, b["p_near"], b["p_tri"], b["p_k"], b["p_w"], b["p_f"], m_node, m_val)
    return (*head, *members, *lists, part_master_ptr, m_node, m_val, b["p_near"], b["p_tri"], b["p_f"], b["p_g"],
            b["p_k"], b["p_e"], b["p_d"], b["p_dw"], *tail)


def _serial_scatter(slaves, tris, tri_local, tri_size, slot_ptr, p_near, p_tri, p_w, p_f, p_g, p_k, p_e, p_d,
                    p_dw, force, row, row_used):
    """The serial pass: slaves in order, their slots in order (the kernel before session 7)."""
    energy = dissipation = work = pen = frac = 0.0
    n_active = 0
    row[:] = 0.0
    for i in range(slaves.size):
        a = slaves[i]
        for j in range(slot_ptr[i], slot_ptr[i + 1]):
            work += p_dw[j]
            g = -p_g[j]
            pen = max(pen, g)
            tn = p_near[j]
            if tn >= 0:
                k = p_k[j]
                row[i] += 2.0 * k
                for m in range(3):
                    row[tri_local[tn, m]] += 2.0 * p_w[j, m] * k
            t = p_tri[j]
            if t < 0:
                continue
            force[a] += p_f[j]
            for m in range(3):
                force[tris[t, m]] -= p_w[j, m] * p_f[j]
            energy += p_e[j]
            dissipation += p_d[j]
            n_active += 1
            frac = max(frac, g / tri_size[t])
    return energy, dissipation, work, n_active, pen, frac, int(np.count_nonzero(row > row_used))


def test_scatter_gives_the_serial_passs_bits_on_one_and_two_threads():
    args, serial = _slots()
    ref = [a.copy() if isinstance(a, np.ndarray) else a for a in serial]
    ref_out = _serial_scatter(*ref)
    assert ref_out[3] > 100 and ref_out[6] > 0  # not vacuous: many acting slots, some rows grown
    runs = [_on_threads(t, CK.scatter, *args) for t in ((1, 2) if numba.config.NUMBA_NUM_THREADS >= 2 else (1,))]
    for out, a in runs:
        assert out == ref_out  # energies, counts and maxima: the same floats
        assert a[-3].tobytes() == ref[-3].tobytes()  # forces
        assert a[-2].tobytes() == ref[-2].tobytes()  # row sums


def test_scatter_on_two_threads_is_the_one_thread_bits():
    _two_threads()
    args, _ = _slots(seed=11, parts=40, nodes=4000, facets_per_part=40)
    (o1, a1), (o2, a2) = _on_threads(1, CK.scatter, *args), _on_threads(2, CK.scatter, *args)
    assert o1 == o2 and a1[-3].tobytes() == a2[-3].tobytes() and a1[-2].tobytes() == a2[-2].tobytes()


def test_part_slot_lists_hold_each_slot_once_per_side_in_slot_order():
    """Slot j appears as 2 j under its slave's part and as 2 j + 1 under its facet's part,
    increasing within each part (logic of the layout the scatter's order rests on)."""
    args, serial = _slots(seed=2)
    slot_ptr = serial[4]
    slot_slave, ptr, part_slot = args[5:8]
    slaves_part = np.repeat(np.arange(slot_ptr.size - 1), np.diff(slot_ptr))
    assert np.array_equal(slot_slave, slaves_part)
    for p in range(ptr.size - 1):
        mine = part_slot[ptr[p]:ptr[p + 1]]
        assert np.all(np.diff(mine // 2) > 0)
    assert np.array_equal(np.sort(part_slot), np.arange(2 * slot_slave.size))


def _serial_part_motion(slaves, slave_part, x, x_ref, n_parts):
    """The serial pass in slave order (the kernel before session 7)."""
    shift = np.zeros((n_parts, 3))
    spread = np.zeros(n_parts)
    count = np.zeros(n_parts)
    for i in range(slaves.size):
        count[slave_part[i]] += 1.0
        for d in range(3):
            shift[slave_part[i], d] += x[slaves[i], d] - x_ref[i, d]
    for p in range(n_parts):
        if count[p] > 0.0:
            shift[p] /= count[p]
    for i in range(slaves.size):
        p = slave_part[i]
        u = [x[slaves[i], d] - x_ref[i, d] - shift[p, d] for d in range(3)]
        spread[p] = max(spread[p], float(np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])))
    return shift, spread


def test_part_motion_and_max_displacement_give_the_serial_bits():
    rng = np.random.default_rng(8)
    n, s, parts = 5000, 3000, 9
    x = rng.normal(size=(n, 3))
    slaves = np.sort(rng.choice(n, size=s, replace=False)).astype(np.int64)
    slave_part = rng.integers(0, parts - 1, size=s).astype(np.int64)  # the last part has none
    x_ref = x[slaves] + rng.normal(scale=0.1, size=(s, 3))
    shift_ref, spread_ref = _serial_part_motion(slaves, slave_part, x, x_ref, parts)
    u2 = ((x[slaves] - x_ref) ** 2).sum(axis=1)
    for threads in (1, 2) if numba.config.NUMBA_NUM_THREADS >= 2 else (1,):
        _, (_, _, _, _, _, shift, spread) = _on_threads(threads, CK.part_motion, *part_members(slave_part, parts),
                                                        slaves, x, x_ref, np.full((parts, 3), 7.0),
                                                        np.full(parts, 7.0))
        assert shift.tobytes() == shift_ref.tobytes() and spread.tobytes() == spread_ref.tobytes()
        m2, _ = _on_threads(threads, CK.max_displacement2, slaves, x, x_ref)
        dx = x[slaves] - x_ref  # the kernel's own expression dx^2 + dy^2 + dz^2, in that order
        assert m2 == float(np.max(dx[:, 0] * dx[:, 0] + dx[:, 1] * dx[:, 1] + dx[:, 2] * dx[:, 2]))
        assert m2 == pytest.approx(u2.max(), rel=1e-15)


def _serial_grow(k_row, k_wall, row0, mass0, mass, inv_mass, v, force, half_dt, omega2_max, omega2_spring):
    """The serial pass in node order (the kernel before session 7)."""
    d_energy = added = omega2 = 0.0
    new_nodes = 0
    for a in range(k_row.size):
        k = k_row[a]
        if k <= 0.0:
            continue
        k_row[a] = 0.0
        need = max((row0[a] + k) / omega2_max, k_wall[a] / omega2_spring)
        k_wall[a] = 0.0
        m = mass[a]
        if need > m:
            p2 = 0.0
            for i in range(3):
                p = m * v[a, i] + half_dt * force[a, i]
                p2 += p * p
                v[a, i] *= m / need
            d_energy += 0.5 * p2 * (1.0 / need - 1.0 / m)
            added += need - m
            new_nodes += m == mass0[a]
            mass[a] = need
            inv_mass[a] = 1.0 / need
            m = need
        omega2 = max(omega2, (row0[a] + k) / m)
    return d_energy, added, new_nodes, omega2


def test_grow_masses_gives_the_serial_bits():
    """Over 3 blocks of BLOCK_NODES nodes, a third of them with springs, half of those made
    heavier (some already heavier before, so that 'new nodes' counts only the first time)."""
    rng = np.random.default_rng(4)
    n = 3 * CK.BLOCK_NODES + 17
    mass0 = rng.random(n) + 0.5
    mass = mass0 * np.where(rng.random(n) < 0.2, 1.5, 1.0)
    k_row = np.where(rng.random(n) < 0.33, rng.random(n) * 2.0, 0.0)
    k_wall = k_row * rng.random(n)
    args = (k_row, k_wall, rng.random(n), mass0, mass, 1.0 / mass, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)),
            0.37, 1.3, 2.9)
    ref = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
    ref_out = _serial_grow(*ref)
    assert ref_out[2] > 100  # not vacuous
    for threads in (1, 2) if numba.config.NUMBA_NUM_THREADS >= 2 else (1,):
        kernel_args = (*args[:2], *no_rows(), *args[2:])
        out, a = _on_threads(threads, grow_masses, *kernel_args, *grow_scratch(n))
        assert out == ref_out
        assert not a[len(kernel_args)].any()  # the flags (grew) left cleared for the next call
        assert all(x.tobytes() == y.tobytes() for x, y in zip([a[0], a[1], *a[6:12]], ref[:8]))


def test_a_restored_term_scatters_its_restored_slots(coarse_spheres):
    """A term restored from a checkpoint (a fresh term, bound, its state restored), with the
    scatter's lists in the checkpoint and without them (before session 7); the master records are
    never in it (session 9, derived on restore): the same contact forces and master records as
    the term it was captured from, bit for bit. And the records that ``pair_forces`` wrote in the
    run are the slot buffers' values in the master order."""
    from mpfem.solver.simulation import Simulation

    model = colliding_spheres(coarse_spheres)
    term = ParticleContact(friction=0.2)
    Simulation(model, [term], duration=8e-6, history_every=10).run()
    forces = term.part_forces(model)
    assert term._n_active > 0 and np.abs(forces).max() > 0.0  # in contact at the end
    at = term.master_pos
    near, acting = term.p_near >= 0, term.p_tri >= 0
    assert near.any() and acting.any() and not acting.all()
    assert np.array_equal(term.m_node[at[near], :3], term.tris[term.p_near[near]])
    assert np.all(term.m_node[at[~near], :3] == -1) and np.array_equal(term.m_node[at, 3], acting.astype(np.int32))
    assert term.m_val[at].tobytes() == np.column_stack([term.p_k, term.p_w, term.p_f]).tobytes()
    saved = term.checkpoint_state()
    assert not set(MASTER_RECORD_STATE) & set(saved) and "p_w" in saved
    old = {k: v for k, v in saved.items() if k not in ("slot_slave", "part_slot_ptr", "part_slot")}
    for state in (saved, old):
        fresh = ParticleContact(friction=0.2)
        fresh.bind(model)
        fresh.restore_state(state)
        assert fresh.part_forces(model).tobytes() == forces.tobytes()
        assert fresh.m_val.tobytes() == term.m_val.tobytes() and np.array_equal(fresh.m_node, term.m_node)
