"""Rigid planar walls: penalty contact of surface nodes, prescribed motion, reaction forces.

Penalty stiffness of a surface node a (LS-DYNA-style, from the elements under it)::

    k_a = penalty_scale * sum_{t in triangles at a} K_e A_t^2 / (3 V_e)

K_e the bulk modulus and V_e the volume of the triangle's element, A_t its area. The spring
bounds the stable increment (``Model.penalty_stable_increment``): a node oscillates at
omega^2 = (2/dt_e)^2 + k_a/m_a under its elements and its spring together.

Motion: fixed; ``velocity`` (mm/s, constant); or ``displacement`` = total (mm) along a unit
direction with an amplitude over the run: "smooth" s(t) = 10 r^3 - 15 r^4 + 6 r^5, r = t/T
(zero velocity and acceleration at both ends, the Abaqus smooth step) or "linear".
Work done by a wall on the body (ALLWK) is integrated with the trapezoidal rule over the wall's
displacement increments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpfem.contact import _wall_kernels as WK
from mpfem.errors import InputError

#: Default penalty scale of walls: a/R-accurate Hertz contact needs the penalty springs well
#: above the contact's own stiffness; 10 keeps the added compliance ~1 % of the approach on
#: meshes with 3+ elements across the contact radius and shortens dt by only ~20 %.
DEFAULT_WALL_PENALTY_SCALE = 10.0

AMPLITUDES = ("smooth", "linear")


def smooth_step(r: float) -> float:
    """10 r^3 - 15 r^4 + 6 r^5 on [0, 1], clamped outside."""
    r = min(max(r, 0.0), 1.0)
    return r * r * r * (10.0 + r * (-15.0 + 6.0 * r))


@dataclass
class WallMotion:
    """Prescribed wall motion. ``displacement(t)`` in mm (3,)."""

    velocity: np.ndarray | None = None
    direction: np.ndarray | None = None
    total: float = 0.0
    amplitude: str = "smooth"
    duration: float = 1.0

    def displacement(self, t: float) -> np.ndarray:
        if self.velocity is not None:
            return self.velocity * t
        if self.direction is None:
            return np.zeros(3)
        r = t / self.duration
        s = smooth_step(r) if self.amplitude == "smooth" else min(max(r, 0.0), 1.0)
        return self.direction * (self.total * s)


class RigidWall:
    """A rigid plane that pushes surface nodes by penalty; see the module docstring."""

    def __init__(self, name: str, point, normal, motion: WallMotion | None = None, friction: float = 0.0,
                 penalty_scale: float = DEFAULT_WALL_PENALTY_SCALE, parts: list[str] | None = None):
        field = f"wall.{name}"
        self.name = name
        self.point0 = np.asarray(point, dtype=np.float64).reshape(3)
        normal = np.asarray(normal, dtype=np.float64).reshape(3)
        length = float(np.linalg.norm(normal))
        if not length > 0 or not math.isfinite(length):
            raise InputError(f"{field}.normal", "has zero length", "give a vector pointing into the material")
        self.normal = normal / length
        if not friction >= 0:
            raise InputError(f"{field}.friction", f"must be >= 0, got {friction}")
        if not penalty_scale > 0:
            raise InputError(f"{field}.penalty_scale", f"must be > 0, got {penalty_scale}")
        self.motion = motion or WallMotion()
        self.friction = float(friction)
        self.penalty_scale = float(penalty_scale)
        self.parts = parts
        self._WK = self._E = self._FD = 0.0
        self._reaction = np.zeros(3)
        self._disp_prev = np.zeros(3)
        self._gap_min = math.inf

    # -- Term protocol ----------------------------------------------------------------------
    def bind(self, model) -> None:
        tris, owner, tri_part = model.surface_triangles, model.surface_owner, model.surface_part
        if self.parts is not None:
            wanted = [model.part_index(p) for p in self.parts]
            keep = np.isin(tri_part, wanted)
            tris, owner = tris[keep], owner[keep]
        X = model.X
        area = 0.5 * np.linalg.norm(np.cross(X[tris[:, 1]] - X[tris[:, 0]], X[tris[:, 2]] - X[tris[:, 0]]), axis=1)
        k_tri = model.bulk_modulus_of_elements(owner) * area**2 / model.volume0[owner] / 3.0
        nodes, inverse = np.unique(tris, return_inverse=True)
        k = np.bincount(inverse.ravel(), weights=np.repeat(k_tri, 3), minlength=nodes.size)
        self.nodes = np.ascontiguousarray(nodes, dtype=np.int64)
        self.k = np.ascontiguousarray(self.penalty_scale * k)
        self.gap = np.zeros(self.nodes.size)
        if self.friction > 0:
            self.ft = np.zeros((self.nodes.size, 3))
            self.x_prev = np.ascontiguousarray(model.X[self.nodes])

    def stable_dt(self, model) -> float:
        return model.penalty_stable_increment(self.nodes, self.k)

    def position(self, t: float) -> np.ndarray:
        return self.point0 + self.motion.displacement(t)

    def apply(self, model, state) -> None:
        disp = self.motion.displacement(state.t)
        p = self.point0 + disp
        n = self.normal
        if self.friction > 0:
            dp = disp - self._disp_prev
            rx, ry, rz, energy, dissipated, gmin = WK.wall_coulomb(
                self.nodes, state.x, self.x_prev, dp[0], dp[1], dp[2], p[0], p[1], p[2], n[0], n[1], n[2],
                self.k, self.friction, self.ft, state.force, self.gap)
            self._FD += dissipated
        else:
            rx, ry, rz, energy, gmin = WK.wall_frictionless(self.nodes, state.x, p[0], p[1], p[2], n[0], n[1], n[2],
                                                            self.k, state.force, self.gap)
        reaction = np.array([rx, ry, rz])
        # work on the body: force on the body is -reaction; trapezoid over the wall increment
        self._WK += float(np.dot(-0.5 * (self._reaction + reaction), disp - self._disp_prev))
        self._reaction = reaction
        self._disp_prev = disp
        self._E = energy
        self._gap_min = min(self._gap_min, gmin)

    def energies(self) -> dict[str, float]:
        return {"ALLWK": self._WK, "ALLCE": self._E, "ALLFD": self._FD}

    def record(self) -> dict:
        return {"position": self.point0 + self._disp_prev, "displacement": self._disp_prev.copy(),
                "force": self._reaction.copy()}

    def summary(self) -> dict:
        return {"max_penetration": max(0.0, -self._gap_min) if math.isfinite(self._gap_min) else 0.0}

    def current_penetration(self) -> float:
        return float(max(0.0, -self.gap.min())) if self.gap.size else 0.0
