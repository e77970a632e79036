"""The die cell (``[cell] kind = "die"``): a die packing in a fixed cylindrical die between two
flat punches, the experiment of the thesis's ch. 4 as a simulation.

Set-up: the packing of ``mpfem packing --cylinder D H`` (its ``packing.json`` records the
cylinder); the die wall is a fixed rigid ``CylinderWall`` (material inside) of diameter
``diameter`` (default the packing's) on the packing's axis, with Coulomb wall friction
``wall_friction`` (mu_wall, the particle contact's ``tau_max`` cap if one is set). The punches
are the two rigid planar walls across the axis at the ends of the fill: the bottom punch is
fixed, the top punch moves with the programme's axial strain (closed die: the only strain). The
punches are frictionless: an instrumented die's punch faces see little radial slip, and wall
friction is what the experiment measures.

Measures (compressive positive): punch forces F_T, F_B (N, the normal reactions of the top and
bottom punches); axial stress F_T / A, A = pi D^2 / 4; the height H(t) between the punches;
relative density = solid volume / (A H). Radial stress sensors: the die-wall pressure (sum of
the normal contact forces of the surface nodes in a band over 2 pi r times the band's width)
over two bands centred at 1/3 and 2/3 of the current height, each SENSOR_BAND_FRACTION of the
height wide, and over the whole wall (the mean radial stress). The instrumented-die reduction
(``mpfem.fit.die.analyse_die``) runs on the simulated forces and the mean radial stress: the
Janssen-Walker mean axial stress and the wall friction coefficient it recovers.

Penalty scales: the die cell's own defaults, contact DIE_PENALTY_SCALE 1.25 and walls
DIE_WALL_PENALTY_SCALE 2.5 (the six-wall cell's are 2.5 and 5; why below and in
docs/compaction.md "The die cell").

The cell keeps the wall cell's machinery: the programme sees an equivalent square cross-section
of edge D sqrt(pi) / 2 (the die's area), so its densities and strains are the die's.
"""

from __future__ import annotations

import math

import numpy as np

from mpfem.compaction.programme import ProgrammeControl
from mpfem.contact.walls import MIRROR_WALL_SCALE_FACTOR
from mpfem.errors import InputError

#: Width of each radial-stress sensor band, as a fraction of the current height (two bands
#: centred at 1/3 and 2/3 of the height: they do not overlap and stay clear of the punch corners).
SENSOR_BAND_FRACTION = 1.0 / 3.0
#: Heights of the sensor bands' centres, fractions of the current height from the bottom punch.
SENSOR_HEIGHTS = (1.0 / 3.0, 2.0 / 3.0)
#: The reduction's wall friction and Janssen-Walker mean are taken as the averages over the
#: history rows whose axial stress lies above this fraction of the final one (the loaded part
#: of the curve, where the stresses are well above the dynamic noise of the first contacts).
DIE_ANALYSIS_STRESS_FRACTION = 0.5
#: The die cell's own particle contact penalty scale, below the six-wall and periodic cells'
#: (compaction.cell.COMPACTION_PENALTY_SCALE 2.5, walls 5). The punches and the die wall carry
#: the contact-aware selective mass (solver.contact_mass), which grows with their scale, and the
#: die's force balance F_T - F_B = wall friction holds up to the compact's momentum rate, which
#: that mass enters. Measured on the elastic slug of tests/compaction/test_die.py (D = H = 2 mm,
#: edge 0.25 mm, 2 % axial strain, 150 steps at 2e-7 s, 2026-12-15; its slug_runs at each scale,
#: numbers in docs/compaction.md "Penalty scales"): at walls 5 the walls add 3.64x the slug's
#: mass, |F_T - F_B| / F_T = 1.03 % at mu = 0 (claim 1 %) and F_B / F_T is 6.4 % off Janssen's
#: exp(-4 mu K H / D) at mu = 0.3 (claim 5 %); at walls 2.5 (1.62x): 0.24 % and 3.5 %. Walls 5
#: without contact mass keep the balance (0.06 %) but their springs cut the increment 4.5x (669
#: steps) and miss Janssen at mu = 0.3 by 5.3 %, so the die keeps the earlier default (f = 1.25,
#: walls 2.5 by the mirror rule) rather than walls without contact mass.
DIE_PENALTY_SCALE = 1.25
#: The die's punches and die wall: the mirror rule of the six-wall cell (MIRROR_WALL_SCALE_FACTOR).
DIE_WALL_PENALTY_SCALE = MIRROR_WALL_SCALE_FACTOR * DIE_PENALTY_SCALE


class DieGeometry:
    """The die of a packing: diameter D (mm), axis index, axis position across it, fill height."""

    def __init__(self, packing, diameter: float | None, axial_axis: int):
        rec = packing.cylinder
        if rec is None:
            raise InputError("cell.packing", "the die cell needs a die packing (packing.json with a cylinder)",
                             "make one with `mpfem packing --cylinder D H`")
        if int(rec["axis"]) != axial_axis:
            raise InputError("cell.axial_axis", f"the die packing's axis is {rec['axis']}, not {axial_axis}",
                             f"set axial_axis = {rec['axis']}")
        d = float(rec["diameter"]) if diameter is None else float(diameter)
        if not math.isfinite(d) or d < float(rec["diameter"]) * (1.0 - 1e-9):
            raise InputError("cell.diameter", f"{d} mm is narrower than the packing's die ({rec['diameter']} mm)",
                             "leave it out (the packing's diameter) or give a wider die")
        self.diameter = d
        self.axis = axial_axis
        across = [i for i in range(3) if i != axial_axis]
        self.point = np.zeros(3)
        self.point[across] = rec["centre"]
        self.point[axial_axis] = float(packing.box_min[axial_axis])
        self.height0 = float(packing.box_max[axial_axis] - packing.box_min[axial_axis])
        self.area = math.pi * d * d / 4.0
        self.equivalent_edge = math.sqrt(self.area)  # the square of the die's area

    def lengths0(self) -> np.ndarray:
        L = np.full(3, self.equivalent_edge)
        L[self.axis] = self.height0
        return L


def check_die_programme(steps) -> None:
    """The die is closed: every loading step must follow the closed-die path."""
    for i, step in enumerate(steps):
        if not step.unload and step.path != "closed-die":
            raise InputError(f"step[{i}].path", f"the die cell runs closed-die only, got {step.path!r}",
                             "drop the path (closed-die is the default) or use kind = \"walls\"")


def die_walls(test) -> list:
    """[bottom punch, top punch, die wall]: the bottom fixed, the top on the programme."""
    from mpfem.compaction.programme import ProgrammeMotion
    from mpfem.contact.walls import CylinderWall, RigidWall

    s, die = test.spec, test.die
    scale = s.wall_penalty_scale
    e = np.zeros(3)
    e[die.axis] = 1.0
    bottom = RigidWall("bottom", test.box_min, e, penalty_scale=scale)
    motion = ProgrammeMotion(die.axis, die.height0, test.programme)
    top = RigidWall("top", test.box_min + die.height0 * e, -e, motion, penalty_scale=scale)
    wall = CylinderWall("die", die.point, e, die.diameter / 2.0, side="inside", penalty_scale=scale,
                        friction=s.wall_friction, tau_max=s.tau_max)
    return [bottom, top, wall]


class DieControl(ProgrammeControl):
    """The programme's term for the die cell: walls = [bottom, top, die]. The axial stress the
    programme sees is F_T / A; the mean stress (F_T / A + 2 sigma_r) / 3; the history rows add
    the punch forces (N) and the radial stress sensors (MPa)."""

    def __init__(self, programme, walls, die: DieGeometry, solid_volume: float, contact=None):
        super().__init__(programme, walls, die.lengths0(), solid_volume, contact)
        self.die = die

    def punch_forces(self) -> tuple[float, float]:
        """(F_T, F_B) in N, compressive positive."""
        a = self.die.axis
        return float(self.walls[1].reaction[a]), float(-self.walls[0].reaction[a])

    def height(self, t: float) -> float:
        return float(self.edge_lengths(t)[self.die.axis])

    def radial_stresses(self, t: float) -> tuple[float, float, float]:
        """(lower sensor, upper sensor, whole wall) die-wall pressure, MPa; the whole wall's is its
        radial force over pi D H."""
        wall, H = self.walls[2], self.height(t)
        bottom = float(self.walls[0].position(t)[self.die.axis] - self.die.point[self.die.axis])
        half = 0.5 * SENSOR_BAND_FRACTION * H
        lower, upper = (wall.band_pressure(bottom + h * H - half, bottom + h * H + half) for h in SENSOR_HEIGHTS)
        # the whole wall: every node's force, the corner nodes pressed a little past the punches included
        return lower, upper, float(wall.record()["radial_force"]) / (math.pi * self.die.diameter * H)

    def stresses(self, t: float) -> tuple[float, float, np.ndarray]:
        top, _ = self.punch_forces()
        axial = top / self.die.area
        radial = self.radial_stresses(t)[2]
        sigma = np.full(3, radial)
        sigma[self.die.axis] = axial
        return float(axial), float(sigma.mean()), sigma

    def record(self) -> dict:
        out = super().record()
        top, bottom = self.punch_forces()
        t = self._state.t if self._state is not None else 0.0
        lower, upper, mean = self.radial_stresses(t)
        out.update({"punch_force_top": top, "punch_force_bottom": bottom, "radial_stress_lower": lower,
                    "radial_stress_upper": upper, "radial_stress_mean": mean, "height": self.height(t)})
        return out


#: History columns the die cell adds to /history/macro (from the control's rows).
DIE_MEASURES = ("punch_force_top", "punch_force_bottom", "radial_stress_lower", "radial_stress_upper",
                "radial_stress_mean")


def die_macro_inputs(history: dict, test) -> tuple[np.ndarray, np.ndarray]:
    """Edge lengths (n, 3) of the equivalent box (the die's area, the punches' distance) and the
    compressive force per axis (n, 3): axial the top punch force, lateral the mean radial stress
    times the equivalent face (so that ``box_measures`` gives sigma_r)."""
    die = test.die
    a = die.axis
    walls = history["walls"]
    H = walls["top"]["position"][:, a] - walls["bottom"]["position"][:, a]
    control = history["terms"]["programme"]
    n = H.size
    lengths = np.full((n, 3), die.equivalent_edge)
    lengths[:, a] = H
    forces = np.zeros((n, 3))
    forces[:, a] = np.asarray(control["punch_force_top"], dtype=np.float64)
    lateral = np.asarray(control["radial_stress_mean"], dtype=np.float64) * die.equivalent_edge * H
    for i in range(3):
        if i != a:
            forces[:, i] = lateral
    return lengths, forces


def die_summary(macro: dict, test, warnings: list) -> dict:
    """``punch_force_top``, ``punch_force_bottom`` (N, at the end of loading), ``die_analysis``
    (the reduction of ``mpfem.fit.die.analyse_die`` on the simulated die: ``wall_friction``, the
    recovered mu, and ``janssen_walker_mean_stress`` MPa, both at the end of loading; the mean
    over the loaded rows (DIE_ANALYSIS_STRESS_FRACTION) in ``wall_friction_loaded_mean``; the
    radial/axial stress ratio K), and the sensors' final radial stresses."""
    from mpfem.fit.die import analyse_die

    die = test.die
    FT, FB = macro["punch_force_top"], macro["punch_force_bottom"]
    end = _end_of_loading(macro, test)
    H = macro["height"]
    out = {"punch_force_top": float(FT[end]), "punch_force_bottom": float(FB[end]),
           "radial_stress_lower": float(macro["radial_stress_lower"][end]),
           "radial_stress_upper": float(macro["radial_stress_upper"][end]),
           "die_diameter": die.diameter}
    # the reduction needs sigma_T >= sigma_B >= 0: rows before the punches both carry load are
    # skipped; the dynamic noise can put F_B a fraction of a percent above F_T without wall
    # friction, and the reduction takes them equal there (mu = 0)
    ok = (FB > 0) & (macro["radial_stress_mean"] > 0)
    FB = np.minimum(FB, FT)
    ok[end + 1:] = False
    if not ok[end]:
        warnings.append("die_analysis: at the end of loading the bottom punch or the die wall carries no load; "
                        "no reduction")
        out["die_analysis"] = {"wall_friction": None, "janssen_walker_mean_stress": None}
        return out
    rows = np.flatnonzero(ok)
    r = analyse_die(die.height0 - H[rows], FT[rows], FB[rows], macro["radial_stress_mean"][rows], die.diameter,
                    die.height0, test.solid_volume * test.spec.density, solid_density=test.spec.density)
    loaded = FT[rows] >= DIE_ANALYSIS_STRESS_FRACTION * FT[end]
    out["die_analysis"] = {"wall_friction": float(r["friction"][-1]),
                           "janssen_walker_mean_stress": float(r["sigma_axial"][-1]),
                           "wall_friction_loaded_mean": float(np.nanmean(r["friction"][loaded])),
                           "stress_ratio": float(r["stress_ratio"][-1]),
                           "wall_friction_used": float(test.spec.wall_friction)}
    return out


def _end_of_loading(macro: dict, test) -> int:
    """The last history row of the last loading step (the whole run without unloading)."""
    steps = macro["step"].astype(int)
    loading = [i for i, s in enumerate(test.steps) if not s.unload]
    rows = np.flatnonzero(np.isin(steps, loading))
    return int(rows[-1]) if rows.size else steps.size - 1


def format_die(summary: dict) -> str:
    """The die cell's lines of ``mpfem compact``: punch forces, sensors, the reduction."""
    da = summary["die_analysis"]
    lines = [f"die (D = {summary['die_diameter']:.4g} mm): punch force top {summary['punch_force_top']:.4g} N, "
             f"bottom {summary['punch_force_bottom']:.4g} N; radial stress at 1/3 and 2/3 of the height "
             f"{summary['radial_stress_lower']:.4g}, {summary['radial_stress_upper']:.4g} MPa"]
    if da["wall_friction"] is not None:
        lines.append(f"  reduction (fit.die): wall friction {da['wall_friction']:.4g} "
                     f"(used {da['wall_friction_used']:.4g}), "
                     f"Janssen-Walker mean axial stress {da['janssen_walker_mean_stress']:.4g} MPa, "
                     f"K = sigma_r / sigma_z {da['stress_ratio']:.3g}")
    return "\n".join(lines)
