"""The periodic cell of a compaction test: no walls, the particles tile space.

The cell is the packing's box, origin fixed, edge lengths following the programme's strains,
and, during a moduli probe's shear stages, a pure shear: the cell matrix (edge vectors as
columns, images at x + H o)::

    L_i(t) = L_i0 exp(E_i(t)),      H(t) = (I + Gamma(t)) diag(L(t)),
    Gamma symmetric, Gamma_yz = gamma_yz / 2, Gamma_zx = gamma_zx / 2, Gamma_xy = gamma_xy / 2

with gamma the programme's engineering shears (``Programme.shear``; zero outside the probe, so
H = diag(L) there). The macroscopic velocity gradient dH/dt H^-1 is then symmetric to first
order in gamma (no spin), and its off-diagonal terms are dgamma/dt / 2.

The particles touch each other and the images of the particles across the faces
(``mpfem.contact.periodic.PeriodicContact``, images at x + s L(t)); nothing else acts on them.
They start at rest, as in the wall cell (whose walls start moving against particles at rest):
the programme's smooth start (zero strain rate at t = 0) brings the images in gently, and the
same start keeps the two cells comparable.

Homogenised Cauchy stress (compressive positive, per axis)::

    Sigma = (1 / V_cell) sum_e sigma_e v_e,     V_cell = det H

over all elements, v_e their current volumes: in a periodic cell the voids carry no stress and
each particle, crossing a face or not, is one whole tile of the medium. In static equilibrium
it equals the virial of the contact forces, (1 / V_cell) sum x (x) f over the contact nodes,
ghost images at their own positions (``PeriodicContact.virial``), the check of the tests. The
``ProgrammeControl`` reads this stress (its ``stress_source``) for the stop conditions of
to_stress and unload steps; the history records per axis the edge length and the force
Sigma_i L_j L_k (N), and the shear stresses ``shear_cauchy`` (Sigma_yz, Sigma_zx, Sigma_xy,
MPa, tension positive), from which ``mpfem.post.box_measures`` gives the same measures as the wall
cell's (Kirchhoff T = J Sigma, work, complementary work).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

#: Central difference step of the cell's strain rate, as a fraction of the segment's duration
#: (the strain is a smooth polynomial in time: the difference is exact to ~1e-12).
RATE_STEP_FRACTION = 1.0e-6


class PeriodicCell:
    """The cell's geometry and its homogenised stress (a solver term that applies no force:
    it keeps the state of the increment for the stress and records L and the forces)."""

    name = "cell"

    def __init__(self, programme, lengths0, axial_axis: int = 2):
        self.programme = programme
        self.lengths0 = np.asarray(lengths0, dtype=np.float64)
        self.axial_axis = int(axial_axis)
        self._state = None
        self._internal = None
        self._cached = (-1, np.zeros((3, 3)))
        self._model_ref = [None]  # a list: checkpoints take no model (contact.term_state)

    # -- geometry -------------------------------------------------------------------------------
    def lengths(self, t: float) -> np.ndarray:
        return self.lengths0 * np.exp(self.programme.strain(t))

    def volume(self, t: float) -> float:
        """det H (mm^3) = det(I + Gamma) L_x L_y L_z, with det(I + Gamma) = 1 + 2 g_yz g_zx g_xy
        - g_yz^2 - g_zx^2 - g_xy^2 (g = gamma / 2; exactly 1 without shear)."""
        g = 0.5 * self.programme.shear(t)
        shear = 1.0 + 2.0 * g[0] * g[1] * g[2] - float(np.dot(g, g))
        return float(np.prod(self.lengths(t))) * shear

    def matrix(self, t: float) -> np.ndarray:
        """(3, 3) the cell matrix H (mm) at time t (module docstring)."""
        return cell_matrix(self.lengths(t), self.programme.shear(t))

    def geometry(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(H (3, 3) mm, dH/dt (3, 3) mm/s) at time t (module docstring)."""
        prog = self.programme
        L = self.lengths(t)
        seg = prog.current
        gamma = prog.shear(t)
        H = cell_matrix(L, gamma)
        if prog.finished_at is not None and t >= prog.finished_at:
            return H, np.zeros((3, 3))
        h = RATE_STEP_FRACTION * seg.duration
        lo = max(t - h, seg.t_start)
        Ldot = L * (seg.strain(t + h) - seg.strain(lo)) / (t + h - lo)
        gdot = (seg.shear(t + h) - seg.shear(lo)) / (t + h - lo)
        return H, shear_matrix(gdot) @ np.diag(L) + (np.eye(3) + shear_matrix(gamma)) @ np.diag(Ldot)

    # -- term protocol ----------------------------------------------------------------------------
    def bind(self, model) -> None:
        from mpfem.solver.terms import InternalForce

        self._model_ref[0] = model
        self._internal = InternalForce()

    def stable_dt(self, model) -> float:
        return math.inf

    def apply(self, model, state) -> None:
        self._state = state

    def energies(self) -> dict:
        return {}

    def checkpoint_state(self) -> dict:
        return {}

    def restore_state(self, saved: dict) -> None:
        self._cached = (-1, np.zeros((3, 3)))

    def stress_tensor(self, state=None) -> np.ndarray:
        """(3, 3) homogenised Cauchy stress (MPa, tension positive) at ``state`` (default: the
        state of the last increment): the volume average over the cell (module docstring)."""
        state = self._state if state is None else state
        model = self._model_ref[0]
        s = volume_integral(model.geometry.tets, state.x, self._internal.element_stresses(model, state))
        out = np.array([[s[0], s[3], s[5]], [s[3], s[1], s[4]], [s[5], s[4], s[2]]])
        return out / self.volume(state.t)

    def stresses(self, t: float) -> np.ndarray:
        """(3,) per-axis homogenised Cauchy stress (MPa, compressive positive) of this increment."""
        if self._state is None:
            return np.zeros(3)
        return -np.diag(self._tensor())

    def shear_stresses(self, t: float) -> np.ndarray:
        """(3,) -(sigma_yz, sigma_zx, sigma_xy) (MPa) of this increment: the homogenised shear
        stresses, signed as the per-axis stresses (compressive positive) for the probe."""
        if self._state is None:
            return np.zeros(3)
        T = self._tensor()
        return -np.array([T[1, 2], T[2, 0], T[0, 1]])

    def _tensor(self) -> np.ndarray:
        """The homogenised Cauchy stress of this increment, computed once per increment."""
        step = self._state.step
        if self._cached[0] != step:
            self._cached = (step, self.stress_tensor().copy())
        return self._cached[1]

    def record(self) -> dict:
        if self._state is None:
            L = self.lengths0
            return {"length": L.copy(), "force": np.zeros(3), "shear_cauchy": np.zeros(3)}
        L = self.lengths(self._state.t)
        area = np.array([L[1] * L[2], L[2] * L[0], L[0] * L[1]])
        return {"length": L, "force": self.stresses(self._state.t) * area,
                "shear_cauchy": -self.shear_stresses(self._state.t)}

    def summary(self) -> dict:
        return {}


def shear_matrix(gamma) -> np.ndarray:
    """(3, 3) symmetric Gamma of engineering shears gamma (yz, zx, xy): Gamma_ij = gamma / 2."""
    g = 0.5 * np.asarray(gamma, dtype=np.float64)
    return np.array([[0.0, g[2], g[1]], [g[2], 0.0, g[0]], [g[1], g[0], 0.0]])


def cell_matrix(L, gamma) -> np.ndarray:
    """(3, 3) H = (I + Gamma) diag(L) (mm; module docstring)."""
    return (np.eye(3) + shear_matrix(gamma)) @ np.diag(np.asarray(L, dtype=np.float64))


@nb.njit(cache=True)
def volume_integral(tets, x, sig):
    """(6,) sum_e sigma_e v_e (MPa mm^3, components xx, yy, zz, xy, yz, zx), v_e the current
    volume det[x1 - x0, x2 - x0, x3 - x0] / 6 of tet e."""
    out = np.zeros(6)
    for e in range(tets.shape[0]):
        i0, i1, i2, i3 = tets[e, 0], tets[e, 1], tets[e, 2], tets[e, 3]
        ax, ay, az = x[i1, 0] - x[i0, 0], x[i1, 1] - x[i0, 1], x[i1, 2] - x[i0, 2]
        bx, by, bz = x[i2, 0] - x[i0, 0], x[i2, 1] - x[i0, 1], x[i2, 2] - x[i0, 2]
        cx, cy, cz = x[i3, 0] - x[i0, 0], x[i3, 1] - x[i0, 1], x[i3, 2] - x[i0, 2]
        v = (ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)) / 6.0
        for k in range(6):
            out[k] += sig[e, k] * v
    return out


def macro_inputs(cell_record: dict) -> tuple[np.ndarray, np.ndarray]:
    """Edge lengths (n, 3) and compressive forces per axis (n, 3) from the cell's history."""
    return np.asarray(cell_record["length"], dtype=np.float64), np.asarray(cell_record["force"], dtype=np.float64)
