"""Kinematic drivers for the verification tests: prescribe x(t) on every node and let the
element kernels update stresses, as a displacement-controlled material test would."""

from __future__ import annotations

import numpy as np

from mpfem.solver.model import PartInput, build_model, new_state
from mpfem.solver.terms import InternalForce

#: Increment of the prescribed kinematics (s); the update is rate independent, so its value
#: only sets the bulk-viscosity rates, which these drivers switch off.
DRIVER_DT = 1.0e-9


def single_part_model(mesh, material, element="tet4-anp"):
    return build_model([PartInput("body", mesh, material, element)], bulk_viscosity=(0.0, 0.0))


def drive(model, positions, state=None):
    """Move every node through the given sequence of position arrays; return the state."""
    state = state or new_state(model)
    internal = InternalForce()
    for x_new in positions:
        state.dt = DRIVER_DT
        state.v[:] = (x_new - state.x) / DRIVER_DT
        state.x[:] = x_new
        internal.apply(model, state)
    return state


def affine_path(X, F_of_s, steps):
    """Positions x = F(s) X for s = 1/steps ... 1."""
    for k in range(1, steps + 1):
        yield X @ F_of_s(k / steps).T


def rotation_z(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def to_matrix(v6):
    xx, yy, zz, xy, yz, zx = v6
    return np.array([[xx, xy, zx], [xy, yy, yz], [zx, yz, zz]])
