"""The kinetic energy of a compaction run, split into the walls' affine motion and the motion
about it (issue 15, "Quasi-static at any size").

A quasi-static loading moves too: between each axis's walls the packing follows the affine
field ``v_i(x) = vhi_i s_i + vlo_i (1 - s_i)``, ``s_i = (x_i - lo_i) / (hi_i - lo_i)`` (lo, hi the
walls' positions, vlo, vhi their velocities), whose energy, (1/6) M v_top^2 for a uniform
column under a punch at v_top, grows as M H^2 / T^2 with the cell however slowly it is loaded
per transit. Only the rest, the fluctuation ``v - v_aff`` (waves, rearrangement, ringing on the
springs), says that the run is not quasi-static. ``AffineKinetic`` records both at every
history output (``sum_a m_a |w_a|^2 / 2``, mJ, with the current masses and the half-step
velocities, so their sum is ALLKE to ~1e-4), and ``summary`` gives their largest ratio to
ALLIE over the second half of the run, on the rows the solver's ``max_ke_ie_ratio`` uses:
``max_affine_ke_ie_ratio`` and ``max_fluctuation_ke_ie_ratio`` (the default job: 1.05 % and
0.27 % of a max_ke_ie_ratio of 1.29 %; docs/compaction.md "Loading time"). The six-wall cell
only; the die and periodic cells give None.
"""

from __future__ import annotations

import numba as nb
import numpy as np

#: Central-difference half-width of the walls' velocities, as a fraction of the increment.
WALL_VELOCITY_EPS = 1e-3


def wall_motion(walls: list, state) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(lo, hi, vlo, vhi), each (3,): the walls' positions (mm) and velocities (mm/s, a central
    difference of the positions; zero at the first row, dt = 0) on each axis at t - dt/2, where
    the half-step velocities live. ``walls``: the six walls, low then high on x, y, z."""
    eps = WALL_VELOCITY_EPS * state.dt
    t = max(state.t - 0.5 * state.dt, eps)
    lo, hi, vlo, vhi = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
    for i in range(3):
        wlo, whi = walls[2 * i], walls[2 * i + 1]
        lo[i], hi[i] = wlo.position(t)[i], whi.position(t)[i]
        if eps > 0:
            vlo[i] = (wlo.position(t + eps)[i] - wlo.position(t - eps)[i]) / (2.0 * eps)
            vhi[i] = (whi.position(t + eps)[i] - whi.position(t - eps)[i]) / (2.0 * eps)
    return lo, hi, vlo, vhi


def affine_velocity(walls: list, state) -> tuple[np.ndarray, np.ndarray]:
    """The walls' affine velocity field at the nodes (n, 3; mm/s) at t - dt/2 and the closing
    speed vhi - vlo of each axis (3,; mm/s), from ``wall_motion``."""
    lo, hi, vlo, vhi = wall_motion(walls, state)
    v_aff = np.zeros_like(state.v)
    for i in range(3):
        s = (state.x[:, i] - lo[i]) / (hi[i] - lo[i])
        v_aff[:, i] = vhi[i] * s + vlo[i] * (1.0 - s)
    return v_aff, vhi - vlo


@nb.njit(cache=True)
def split_kinetic_energies(x, v, mass, lo, hi, vlo, vhi):
    """(affine, fluctuation) kinetic energies (mJ) of nodes at x (n, 3) mm with half-step
    velocities v (n, 3) mm/s and masses (n,) t, one serial pass (no (n, 3) temporaries)::

        s_i = (x_i - lo_i) / (hi_i - lo_i),   w_i = vhi_i s_i + vlo_i (1 - s_i)   (the affine field)
        affine = sum_a m_a |w_a|^2 / 2,   fluctuation = sum_a m_a |v_a - w_a|^2 / 2
    """
    affine = 0.0
    fluctuation = 0.0
    for a in range(x.shape[0]):
        ww = 0.0
        dd = 0.0
        for i in range(3):
            s = (x[a, i] - lo[i]) / (hi[i] - lo[i])
            w = vhi[i] * s + vlo[i] * (1.0 - s)
            d = v[a, i] - w
            ww += w * w
            dd += d * d
        affine += mass[a] * ww
        fluctuation += mass[a] * dd
    return 0.5 * affine, 0.5 * fluctuation


class AffineKinetic:
    """Observer of a six-wall cell: per history output, the affine and fluctuation kinetic
    energies (mJ); its rows travel in the checkpoint."""

    name = "affine_kinetic"

    def __init__(self, model, walls: list):
        """``walls``: the cell's six walls, low then high on x, y, z (CompactionTest.walls)."""
        self.mass = model.masses.mass  # updated in place by selective mass scaling
        self.walls = walls
        self.rows: list[tuple[float, float]] = []

    def record(self, state) -> None:
        self.rows.append(split_kinetic_energies(state.x, state.v, self.mass, *wall_motion(self.walls, state)))

    def checkpoint_state(self) -> dict:
        return {"rows": np.asarray(self.rows, dtype=np.float64).reshape(-1, 2)}

    def restore_state(self, saved: dict) -> None:
        self.rows = [(float(a), float(f)) for a, f in np.asarray(saved["rows"]).reshape(-1, 2)]

    def summary(self, history: dict) -> dict:
        """``max_affine_ke_ie_ratio``, ``max_fluctuation_ke_ie_ratio``: the largest ratio of each
        part to ALLIE on the history rows of the second half (None without such rows, or when
        the rows do not match the history's, e.g. a run resumed from an older checkpoint)."""
        from mpfem.solver.simulation import quasi_static_rows

        none = {"max_affine_ke_ie_ratio": None, "max_fluctuation_ke_ie_ratio": None}
        if len(self.rows) != history["time"].size or history["time"].size == 0:
            return none
        rows, ie = np.asarray(self.rows), history["energy"]["ALLIE"]
        ok = quasi_static_rows(history)  # the rows of the solver's max_ke_ie_ratio
        if not np.any(ok):
            return none
        return {"max_affine_ke_ie_ratio": float(np.max(rows[ok, 0] / ie[ok])),
                "max_fluctuation_ke_ie_ratio": float(np.max(rows[ok, 1] / ie[ok]))}
