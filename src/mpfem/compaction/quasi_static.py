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

import numpy as np

#: Central-difference half-width of the walls' velocities, as a fraction of the increment.
WALL_VELOCITY_EPS = 1e-3


def affine_velocity(walls: list, state) -> tuple[np.ndarray, np.ndarray]:
    """The walls' affine velocity field at the nodes (n, 3; mm/s) at t - dt/2, where the
    half-step velocities live, and the closing speed vhi - vlo of each axis (3,; mm/s, from a
    central difference of the walls' positions; zero at the first row, dt = 0). ``walls``: the
    six walls, low then high on x, y, z."""
    eps = WALL_VELOCITY_EPS * state.dt
    t = max(state.t - 0.5 * state.dt, eps)
    v_aff = np.zeros_like(state.v)
    speed = np.zeros(3)
    for i in range(3):
        lo, hi = walls[2 * i], walls[2 * i + 1]
        plo, phi = lo.position(t)[i], hi.position(t)[i]
        if eps > 0:
            vlo = (lo.position(t + eps)[i] - lo.position(t - eps)[i]) / (2.0 * eps)
            vhi = (hi.position(t + eps)[i] - hi.position(t - eps)[i]) / (2.0 * eps)
        else:  # the first row, at rest
            vlo = vhi = 0.0
        s = (state.x[:, i] - plo) / (phi - plo)
        v_aff[:, i] = vhi * s + vlo * (1.0 - s)
        speed[i] = vhi - vlo
    return v_aff, speed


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
        v_aff, _ = affine_velocity(self.walls, state)
        dv = state.v - v_aff
        self.rows.append((0.5 * float(self.mass @ np.einsum("ij,ij->i", v_aff, v_aff)),
                          0.5 * float(self.mass @ np.einsum("ij,ij->i", dv, dv))))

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
