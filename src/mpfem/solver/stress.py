"""Element stresses of a state, for output and tests (numpy; not in the step loop).

Cauchy stress per element as (m, 6) in the order (xx, yy, zz, xy, yz, zx), MPa, without the
bulk-viscosity part: deviator from the material (neo-Hookean from F, or the J2 state divided by
J) plus the mean stress of the element formulation (element K ln J / J for tet4, the mean of the
nodal values for tet4-anp).
"""

from __future__ import annotations

import numpy as np


def element_jacobians(model, x: np.ndarray) -> np.ndarray:
    """J = v / V0 of every element at positions x."""
    p = x[model.tets]
    vol = np.einsum("ij,ij->i", p[:, 1] - p[:, 0], np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0])) / 6.0
    return vol / model.volume0


def nodal_mean_stress(model, x: np.ndarray) -> np.ndarray:
    """Nodal Cauchy mean stress p_a = K ln J_a / J_a of the averaged-nodal-pressure tet."""
    J = element_jacobians(model, x)
    vol = J * model.volume0
    Ja = np.bincount(model.tets.ravel(), weights=np.repeat(vol, 4), minlength=model.n_nodes) / model.node_volume0
    return model.node_K * np.log(Ja) / Ja


def cauchy_stress(model, state) -> np.ndarray:
    J = element_jacobians(model, state.x)
    out = np.zeros((model.n_elements, 6))
    p_nodal = None
    for g, sv in zip(model.groups, state.statevars):
        sl = slice(g.elem_start, g.elem_stop)
        Jg = J[sl]
        if sv is not None:
            dev = sv[:, :6] / Jg[:, None]
        else:
            tets = model.tets[sl]
            p = state.x[tets]
            D = np.transpose(p[:, 1:] - p[:, :1], (0, 2, 1))
            F = D @ model.dref_inv[sl].reshape(-1, 3, 3)
            b = F @ np.transpose(F, (0, 2, 1))
            mu = model.mat_mu[model.elem_mat[sl]]
            bdev = b - (np.trace(b, axis1=1, axis2=2) / 3.0)[:, None, None] * np.eye(3)
            s = (mu * Jg ** (-5.0 / 3.0))[:, None, None] * bdev
            dev = np.stack([s[:, 0, 0], s[:, 1, 1], s[:, 2, 2], s[:, 0, 1], s[:, 1, 2], s[:, 2, 0]], axis=1)
        if g.nodal_pressure:
            if p_nodal is None:
                p_nodal = nodal_mean_stress(model, state.x)
            mean = p_nodal[model.tets[sl]].mean(axis=1)
        else:
            mean = model.mat_K[model.elem_mat[sl]] * np.log(Jg) / Jg
        out[sl] = dev
        out[sl, :3] += mean[:, None]
    return out


def von_mises(stress: np.ndarray) -> np.ndarray:
    s = stress.copy()
    m = s[:, :3].mean(axis=1)
    s[:, :3] -= m[:, None]
    return np.sqrt(1.5 * (np.sum(s[:, :3] ** 2, axis=1) + 2.0 * np.sum(s[:, 3:] ** 2, axis=1)))
