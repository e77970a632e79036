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
    return (model.mass[:, None] * state.v).sum(axis=0)


def centroid(model, state, part):
    p = model.parts[model.part_index(part)]
    sl = slice(p.node_start, p.node_stop)
    w = model.mass[sl]
    return (w[:, None] * state.x[sl]).sum(axis=0) / w.sum()
