"""Walls over the nodes near them (``contact.walls.NodeMotion``) against the loop over every node.

Reference (another code path): the same walls without a shared ``NodeMotion`` loop over every
surface node at every apply, one kernel call per wall (``wall_frictionless``), while the walls
that share a ``NodeMotion`` are evaluated together in one call (``walls_frictionless``, the
``_WallGroup``). Six walls of a box cell, the body's nodes moved by random increments and the
moving walls advancing, so that nodes enter and leave the walls' bands and the near lists are
made again many times: the forces, reactions, energies, deepest gaps and reach sets must have
the same bits (the near list holds every node with a gap below the reach, and the sums run in
node order), and the history's solid volume kernel must give numpy's volume. The same holds
when a grouped wall is applied a second time in an increment (it is then evaluated alone), for
the springs the walls hand contact-aware mass scaling (``add_skin_springs`` over the looped
nodes against ``add_near_springs`` over every node), and across a checkpoint restored into
fresh walls.
"""

import numpy as np

from mpfem.contact.walls import NodeMotion, RigidWall, WallMotion
from mpfem.solver.contact_mass import add_near_springs
from mpfem.material.base import Elastic
from mpfem.mesh.primitives import box
from mpfem.solver import _kernels as solver_kernels
from mpfem.solver.model import PartInput, build_model

EDGE = 1.0  # mm, the box
DIVISIONS = 6
STEPS = 400
#: random node increment per step (mm), a tenth of an element: over the run the nodes wander about
#: two elements, far more than the walls' bands, so nodes from deep inside reach the walls and the
#: near lists are made again every few steps (a tracker that never expired its lists fails here)
JITTER = 1.5e-2
#: the moving walls advance this far over the run (mm): into the box by a fifth of an element
TRAVEL = 0.2 * EDGE / DIVISIONS


class _State:
    def __init__(self, x):
        self.x = x
        self.force = np.zeros_like(x)
        self.t = 0.0
        self.step = 0


def _walls(node_motion):
    walls = []
    for i in range(3):
        e = np.zeros(3)
        e[i] = 1.0
        walls.append(RigidWall(f"lo{i}", np.zeros(3), e, node_motion=node_motion))
        motion = WallMotion(direction=-e, total=TRAVEL, duration=1.0, amplitude="linear")
        walls.append(RigidWall(f"hi{i}", EDGE * e, -e, motion, node_motion=node_motion))
    return walls


def _cube_with_walls():
    """The jittered cube's model, its six walls sharing a NodeMotion and the same six walls each
    looping over every node, all bound."""
    mesh = box((EDGE, EDGE, EDGE), (DIVISIONS,) * 3)
    model = build_model([PartInput("cube", mesh, Elastic(1000.0, 0.3, 1e-9))])
    near, every = _walls(NodeMotion()), _walls(None)
    for w in near + every:
        w.bind(model)
    return model, near, every


def _jittered_states(model, seed):
    """Yield (step, x, a, b, rng) for STEPS increments: x the nodes moved by a random jitter, two
    states with those positions, zero force and the increment's step and time, and the generator
    (for the test's own draws, which then follow the jitter's as before)."""
    rng = np.random.default_rng(seed)
    x = model.geometry.X.copy()
    a, b = _State(x.copy()), _State(x.copy())
    for step in range(STEPS):
        x += rng.normal(scale=JITTER, size=x.shape)
        for s in (a, b):
            s.x[:] = x
            s.force[:] = 0.0
            s.t = step / STEPS
            s.step = step
        yield step, x, a, b, rng


def test_walls_over_their_near_nodes_give_the_bits_of_the_loop_over_every_node():
    model, near, every = _cube_with_walls()
    for step, _, a, b, _ in _jittered_states(model, seed=7):
        for wn, we in zip(near, every):
            wn.apply(model, a)
            we.apply(model, b)
            assert np.array_equal(wn.reaction, we.reaction), (step, wn.name)
            assert wn._E == we._E and wn._gap_min == we._gap_min and wn._work == we._work
            assert np.array_equal(wn.near, we.near)
        assert np.array_equal(a.force, b.force), step
    # the near lists did their work: each wall looped over a fraction of the nodes, and they
    # were made again as the nodes moved
    for w in near:
        assert 0 < w._near_nodes.size < 0.5 * w.nodes.size, w.name
    assert near[0]._motion.epoch > 3


#: contact-aware mass scaling's skin (mm), well within the walls' reach (one median edge, 1/6 mm)
SKIN = 0.05
#: a checkpoint is taken and restored into fresh walls at this step
RESTORE_AT = 150


def test_grouped_walls_applied_again_skin_springs_and_restore_keep_the_bits():
    model, near, every = _cube_with_walls()
    for step, x, a, b, rng in _jittered_states(model, seed=11):
        twice = int(rng.integers(len(near)))  # this wall is applied a second time (evaluated alone)
        for j, (wn, we) in enumerate(zip(near, every)):
            for _ in range(2 if j == twice else 1):
                wn.apply(model, a)
                we.apply(model, b)
        assert np.array_equal(a.force, b.force), step
        k_row = [np.zeros(model.n_nodes) for _ in range(4)]
        for wn, we in zip(near, every):
            assert np.array_equal(wn.reaction, we.reaction) and wn._work == we._work, (step, wn.name)
            wn.add_skin_springs(SKIN, k_row[0], k_row[1])
            nodes, k = we.penalty_springs(model)
            add_near_springs(nodes, k, we.gap, SKIN, k_row[2])
            add_near_springs(nodes, k, we.gap, SKIN, k_row[3])
        assert all(np.array_equal(k_row[i], k_row[i + 2]) for i in (0, 1)), step
        if step == RESTORE_AT:  # the grouped walls' state into fresh walls, bound and applied once
            saved = [w.checkpoint_state() for w in near]
            near = _walls(NodeMotion())
            scratch = _State(x.copy())
            for w, state in zip(near, saved):
                w.bind(model)
            for w, state in zip(near, saved):
                w.apply(model, scratch)
            for w, state in zip(near, saved):
                w.restore_state(state)
    assert np.any(k_row[0] > 0)  # the skin held springs at the end


def test_solid_volume_kernel_gives_numpys_volumes():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(500, 3))
    tets = rng.integers(0, 500, size=(4000, 4))
    p = x[tets]
    reference = np.einsum("ij,ij->i", p[:, 1] - p[:, 0], np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]))
    out = np.empty(tets.shape[0])
    solver_kernels.tet_volumes6(tets, x, out)
    # the same products summed in einsum's order: bitwise here; 1e-15 relative of the largest
    # term allows a numpy build that sums the three products in another order (round-off only)
    scale = np.abs(p).max() ** 3
    np.testing.assert_allclose(out, reference, rtol=0.0, atol=1e-15 * scale * 8)
