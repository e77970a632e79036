"""The stability suite: stiff and extreme cases that must run stably or stop cleanly.

Each case is a small scene (a few hundred to a few thousand tets, a few thousand steps) and a
statement of what is acceptable. ``run_case(name)`` runs it and classifies the outcome:

``"stable"``  the run completed and is trustworthy: energy balance error below
              ``ENERGY_TOLERANCE`` of the peak energy (the summary's ``energy_balance_error``),
              every history value finite, no inverted element at the end (worst quality > 0),
              at least ``MIN_STABLE_STEPS`` steps (an unstable increment shows within them),
              the first increment below the critical one 2 / sqrt(lambda_max(M^-1 K)) of the
              assembled operator (``critical_increment``: scipy eigsh, K assembled here from the
              tet4 formulas and the walls' springs, independent of the solver's estimator), and
              the case's own physical checks pass (e.g. ALLFD >= 0 at every step);
``"error"``   the run stopped with an ``MpfemError`` (``InstabilityError`` in the step loop, or an
              ``InputError`` before the first step) whose message names the cause;
``"fail"``    neither: the run completed with numbers that break the criteria above. This is
              the outcome the suite exists to rule out ("never garbage numbers").

A case whose contact chatters turns round-off into a different run (the node renumbering, a
change of summation order, moved ``stiffness_contrast_200`` from 1e-4 to 2e-2): it sets
``Case.ensemble`` and its energy balance is judged over the run as built and that many copies
with initial velocities perturbed at round-off level (``ROUND_OFF_VELOCITY``), by the worst of
them; the row's ``energy_balance_error_ensemble`` has the spread (docs/study.md, "Round-off
ensembles").

A case passes when its outcome is one it allows (``Case.expect``) and, for an error, the message
matches ``Case.error_pattern``. ``mpfem verify stability [--json]`` prints the table, and
``tests/stability`` asserts every case.

All scenes run on one thread (``solver.threads = 1``): they are a few hundred elements, and on
a busy machine the parallel regions' start-up costs more than the arithmetic.

Units: mm, N, MPa, t/mm^3, s, mJ.
"""

from __future__ import annotations

import copy
import math
import re
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from mpfem.errors import MpfemError

#: A completed run is stable when its energy balance error is below this fraction of the peak
#: energy (the issue's 1 %).
ENERGY_TOLERANCE = 0.01
#: Relative slack on "the first increment is below the critical one" (eigsh converges the
#: largest eigenvalue to about 1e-10 relative; the increment is its inverse square root).
DT_SLACK = 1e-9
#: A "stable" case must run at least this many steps: an increment above the limit grows its
#: highest mode by a factor > 1 per step, visible in the energy balance within a few hundred.
MIN_STABLE_STEPS = 300
#: ALLFD may not decrease between steps by more than this fraction of its final value
#: (round-off of the sum over contact pairs).
ALLFD_ROUNDOFF = 1e-12
#: Round-off ensemble (``Case.ensemble``): a case whose contact chatters amplifies round-off (a
#: change of summation order, e.g. the node renumbering) into a different run, so its energy
#: error is judged over the run as built and ``ensemble`` copies whose initial velocities are
#: perturbed by this much (mm/s, Gaussian, seeds 0, 1, ...): 1e-12 of the walls' ~1e3 mm/s, the
#: relative size of a summation-order change after a few operations.
ROUND_OFF_VELOCITY = 1.0e-9

# -- materials (thesis Table 6-1 for MCC; a structural steel) ------------------------------------
MCC = {"model": "j2", "E": 1500.0, "nu": 0.35, "density": 1.48e-9, "hardening": [[0.0, 45.0], [0.5, 100.0]]}
MCC_ELASTIC = {"model": "elastic", "E": 1500.0, "nu": 0.35, "density": 1.48e-9}
STEEL_E = 200.0e3  # MPa
STEEL_DENSITY = 7.85e-9  # t/mm^3
#: Default particle-contact penalty scale (mpfem.contact.penalty.DEFAULT_PENALTY_SCALE) and wall
#: penalty scale (mpfem.contact.walls.DEFAULT_WALL_PENALTY_SCALE); the stiff/soft cases use
#: STIFF_FACTOR and SOFT_FACTOR times these.
STIFF_FACTOR = 1.0e3
SOFT_FACTOR = 1.0e-2


def _dilatational_speed(E, nu, rho) -> float:
    """c_d = sqrt((K + 4/3 G) / rho) (mm/s)."""
    return math.sqrt(E * (1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu) * rho))


# -- scene builders ---------------------------------------------------------------------------
def _cube(material: dict, divisions=4, strain=0.05, duration=2.0e-5, element=None, top=None, bottom=None,
          length=1.0) -> dict:
    """A cube of edge ``length`` between a fixed bottom wall and a top wall moving down by
    ``strain * length`` (smooth step)."""
    top = {"name": "top", "point": [0.0, 0.0, length], "normal": [0.0, 0.0, -1.0],
           "displacement": {"direction": [0.0, 0.0, -1.0], "total": strain * length}, **(top or {})}
    bottom = {"name": "bottom", "point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0], **(bottom or {})}
    solver = {"duration": duration, "threads": 1}
    if element:
        solver["element"] = element
    return {"material": {"m": material},
            "part": [{"name": "cube", "material": "m",
                      "box": {"lengths": [length] * 3, "divisions": [divisions] * 3}}],
            "wall": [top, bottom], "solver": solver, "output": {"history_every": 10}}


def _blocks(lower: dict, upper: dict, contact: dict, strain=0.02, duration=2.0e-5, divisions=4,
            gap=1.0e-3, upper_origin_z=None, top_wall=None, bottom_friction=0.0) -> dict:
    """A 1 x 1 x 0.5 mm block on a 2 x 2 x 0.5 mm base (shifted by half a base cell, so that no
    node of one lies on an edge of the other), ``gap`` mm apart, squeezed by a top wall moving
    down by ``strain`` of the stack height; particle contact between them."""
    n = divisions
    cell = 2.0 / (2 * n)
    z0 = 0.5 + gap if upper_origin_z is None else upper_origin_z
    height = z0 + 0.5
    top = {"name": "top", "point": [0.0, 0.0, height], "normal": [0.0, 0.0, -1.0],
           "displacement": {"direction": [0.0, 0.0, -1.0], "total": strain * height}}
    top.update(top_wall or {})
    return {"material": {"lower": lower, "upper": upper},
            "part": [{"name": "base", "material": "lower",
                      "box": {"lengths": [2.0, 2.0, 0.5], "divisions": [2 * n, 2 * n, max(1, n // 2)],
                              "origin": [-1.0, -1.0, 0.0]}},
                     {"name": "block", "material": "upper",
                      "box": {"lengths": [1.0, 1.0, 0.5], "divisions": [n, n, max(1, n // 2)],
                              "origin": [-0.5 + 0.5 * cell, -0.5 + 0.5 * cell, z0]}}],
            "wall": [top, {"name": "bottom", "point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0],
                           "friction": bottom_friction}],
            "contact": contact,
            "solver": {"duration": duration, "threads": 1}, "output": {"history_every": 10}}


def _j2(E, sigma_y, nu=0.3, rho=STEEL_DENSITY, hardening_slope=None):
    H = hardening_slope if hardening_slope is not None else 0.01 * E
    return {"model": "j2", "E": E, "nu": nu, "density": rho, "hardening": [[0.0, sigma_y], [1.0, sigma_y + H]]}


def stiff_ratio_scene(ratio: float) -> dict:
    """Steel-like J2 cube (E = 200 GPa) with sigma_y = E / ratio, compressed 5 % between walls."""
    return _cube(_j2(STEEL_E, STEEL_E / ratio), divisions=4, strain=0.05, duration=1.0e-5)


#: Increment safety factor of the stiffness-contrast companion case: the steel block's top corner
#: nodes start to chatter against the top wall between dt_safety 0.8 and 0.9 (20 perturbed
#: copies each: none at 0.8, 0.7, 0.6; docs/verification.md); 0.6 stays well clear of that.
CONTRAST_DT_SAFETY = 0.6
#: Perturbed copies of the stiffness-contrast cases (``Case.ensemble``): at dt_safety 0.9 about a
#: third of them land above 1 % (40 measured), so the worst of 9 runs is above it but for a
#: chance of 0.7^9 = 4 %; at 0.6 all agree to 1e-12.
CONTRAST_ENSEMBLE = 8


def stiffness_contrast_scene(dt_safety: float | None = None) -> dict:
    """A 200 GPa steel block pressed into a 1 GPa base (stiffness contrast 200), elastic."""
    steel = {"model": "elastic", "E": STEEL_E, "nu": 0.3, "density": STEEL_DENSITY}
    soft = {"model": "elastic", "E": 1.0e3, "nu": 0.3, "density": 1.5e-9}
    scene = _blocks(soft, steel, {"friction": 0.0}, strain=0.01, duration=1.0e-5)
    if dt_safety is not None:
        scene["solver"]["dt_safety"] = dt_safety
    return scene


def near_incompressible_scene() -> dict:
    """Elastic cube with nu = 0.499 (anti-locking tet4-anp), compressed 3 % between walls with
    friction 0.3 (the friction makes the state non-uniform, where locking would show)."""
    mat = {"model": "elastic", "E": 1500.0, "nu": 0.499, "density": 1.48e-9}
    return _cube(mat, divisions=4, strain=0.03, duration=1.0e-5, element="tet4-anp",
                 top={"friction": 0.3}, bottom={"friction": 0.3})


def isochoric_plastic_scene() -> dict:
    """Perfectly plastic J2 cube (sigma_y = 45 MPa) pressed to 40 % axial strain between
    frictionless walls: the flow is isochoric (tet4-anp)."""
    mat = {"model": "j2", "E": 1500.0, "nu": 0.35, "density": 1.48e-9, "hardening": [[0.0, 45.0]]}
    scene = _cube(mat, divisions=4, strain=0.4, duration=1.0e-4, element="tet4-anp")
    scene["solver"]["mass_scaling"] = {"factor": 4.0}
    return scene


def wall_penalty_scene(factor: float, duration: float = 2.0e-5) -> dict:
    """The MCC J2 cube with both walls at ``factor`` times the default wall penalty scale."""
    from mpfem.contact.walls import DEFAULT_WALL_PENALTY_SCALE

    k = factor * DEFAULT_WALL_PENALTY_SCALE
    return _cube(MCC, divisions=4, strain=0.05, duration=duration, top={"penalty_scale": k},
                 bottom={"penalty_scale": k})


#: Durations (s) that give the soft-penalty and mass-scaled cases several hundred increments.
SOFT_WALL_DURATION = 4.0e-5
SOFT_CONTACT_DURATION = 3.0e-5
SLIVER_DURATION = 2.0e-5


def particle_penalty_scene(factor: float, duration: float = 5.0e-6) -> dict:
    """An MCC block on an MCC base, particle contact at ``factor`` times the default scale
    (coarse, 120 tets: the stiff spring cuts the increment ~30x)."""
    from mpfem.contact.penalty import DEFAULT_PENALTY_SCALE

    return _blocks(MCC, MCC, {"penalty_scale": factor * DEFAULT_PENALTY_SCALE}, strain=0.03, duration=duration,
                   divisions=2)


def sliver_mesh(flatten: float = 0.95):
    """A 3 x 3 x 3 Kuhn box (1 mm, 162 tets) whose interior node (1/3, 1/3, 1/3) is moved
    ``flatten`` of the way onto the opposite face of one of its tets: two tets become flat
    (smallest dihedral angle 2.9 deg at 0.95, quality 0.007), every tet keeps a positive volume."""
    from mpfem.mesh.core import TetMesh
    from mpfem.mesh.primitives import box

    mesh = box((1.0, 1.0, 1.0), (3, 3, 3))
    P = mesh.points.copy()
    a = int(np.argmin(np.linalg.norm(P - 1.0 / 3.0, axis=1)))
    t = [i for i in np.flatnonzero((mesh.tets == a).any(axis=1))][6]
    p0, p1, p2 = P[[n for n in mesh.tets[t] if n != a]]
    normal = np.cross(p1 - p0, p2 - p0)
    normal /= np.linalg.norm(normal)
    P[a] -= flatten * float(np.dot(P[a] - p0, normal)) * normal
    return TetMesh(P, mesh.tets.copy())


def sliver_scene(target_dt: float | None = None) -> dict:
    scene = _cube(MCC, strain=0.02, duration=SLIVER_DURATION if target_dt else 1.0e-5)
    scene["part"] = [{"name": "cube", "material": "m", "mesh": sliver_mesh()}]
    if target_dt:
        scene["solver"]["mass_scaling"] = {"target_dt": target_dt}
    return scene


def sliver_free_increment() -> float:
    """The stable increment (s, with the default safety 0.9) of the same box and walls without
    the flat elements: the target that mass scaling restores. On this coarse box the walls'
    penalty springs, not the elements, set it (3.5x below the element limit)."""
    from mpfem.scene import Scene

    sim = Scene.from_dict(_cube(MCC, divisions=3)).simulation()
    for term in sim.terms:
        term.bind(sim.model)
    return 0.9 * _stable_limit(sim)


def large_dt_scene(dt_safety: float | None = None, forced_factor: float | None = None) -> dict:
    """The MCC cube with ``dt_safety`` above 1, or a forced increment ``forced_factor`` times the
    stable limit (elements and wall springs)."""
    from mpfem.scene import Scene

    scene = _cube(MCC, divisions=3, strain=0.02, duration=2.0e-5)
    if dt_safety is not None:
        scene["solver"]["dt_safety"] = dt_safety
    if forced_factor is not None:
        sim = Scene.from_dict(scene).simulation()
        for term in sim.terms:
            term.bind(sim.model)
        scene["solver"]["dt"] = forced_factor * _stable_limit(sim)
    return scene


#: Wall speed of the impact cases, as a fraction of the dilatational wave speed, and a smaller
#: increment safety factor for comparison. Measured energy balance errors (4 elements per edge,
#: walls' springs summed per node in the increment): 0.57 % at 0.8 c_d with dt_safety 0.9,
#: 0.16 % with 0.3; 0.6 % from 0.3 to 0.95 c_d. (Before the per-node spring sum the default
#: gave 1.6 % at 0.3 c_d, 4.1 % at 0.5 c_d and 10 % at 0.8 c_d.)
IMPACT_SPEED_FRACTION = 0.8
IMPACT_DT_SAFETY = 0.3


def impact_scene(dt_safety: float | None = None) -> dict:
    """The MCC J2 cube hit by the top wall at ``IMPACT_SPEED_FRACTION`` of the dilatational wave
    speed (~1000 m/s), for the time the wall needs to travel 30 % of the cube (the wall crosses
    most of an element per increment, so this is about 10 increments at dt_safety 0.9; holding
    the wall longer crushes the first layer of elements flat, and the increment collapses)."""
    c = _dilatational_speed(MCC["E"], MCC["nu"], MCC["density"])
    v = IMPACT_SPEED_FRACTION * c
    scene = _cube(MCC, divisions=4, duration=0.3 / v)
    if dt_safety is not None:
        scene["solver"]["dt_safety"] = dt_safety
    scene["wall"][0] = {"name": "top", "point": [0.0, 0.0, 1.0], "normal": [0.0, 0.0, -1.0],
                        "velocity": [0.0, 0.0, -v]}
    scene["output"]["history_every"] = 1
    return scene


#: The impact lasts this few increments by nature (see ``impact_scene``): the cases check the
#: energy balance at every step instead of running several hundred.
IMPACT_MIN_STEPS = 9


#: Closed-die case: target relative density, and the die friction.
DIE_DENSITY = 0.95
DIE_FRICTION = 0.5
DIE_RADIUS = 0.45


def die_scene() -> dict:
    """One MCC J2 granule (R = 0.45 mm, mesh 0.12 mm) in a closed die: a square die of side 2R
    (four fixed walls), a fixed bottom and a punch pressing to relative density
    ``DIE_DENSITY`` (sphere volume / box volume), friction ``DIE_FRICTION`` on every wall."""
    R = DIE_RADIUS
    height = 4.0 / 3.0 * math.pi * R**3 / (DIE_DENSITY * 4.0 * R * R)
    walls = [{"name": "top", "point": [0.0, 0.0, R], "normal": [0.0, 0.0, -1.0],
              "displacement": {"direction": [0.0, 0.0, -1.0], "total": 2.0 * R - height}}]
    for name, axis, sign in (("bottom", 2, 1.0), ("xmin", 0, 1.0), ("xmax", 0, -1.0), ("ymin", 1, 1.0),
                             ("ymax", 1, -1.0)):
        point, normal = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        point[axis], normal[axis] = -sign * R, sign
        walls.append({"name": name, "point": point, "normal": normal})
    for w in walls:
        w["friction"] = DIE_FRICTION
    return {"material": {"mcc": MCC},
            "part": [{"name": "granule", "material": "mcc", "sphere": {"radius": R}, "mesh_size": 0.12}],
            "wall": walls,
            "solver": {"duration": 2.0e-4, "threads": 1, "mass_scaling": {"factor": 4.0}},
            "output": {"history_every": 20}}


#: The overlap cases run 40 wave transits of the 0.5 mm block (c = sqrt(E / rho) ~ 1e6 mm/s):
#: the push of solver.initial_overlap = 'warn' takes the first half, slow against a transit.
OVERLAP_DURATION = 2.0e-5
#: An overlap that 'shrink' may clear: shrinking both parts by ~0.6 % (under scene.MAX_SHRINK)...
SMALL_OVERLAP = 0.002
#: ... after which the top wall squeezes the stack by this strain (a run with energies to balance).
SQUEEZE = 0.02


def overlap_scene(overlap: float = 0.05, option: str | None = None, strain: float = 0.0) -> dict:
    """An MCC block sunk ``overlap`` mm into its base at the start (elastic, at rest), between
    two walls (fixed, so that pushing the overlap out compresses both; the top one moves down by
    ``strain`` of the stack height if given); ``option`` sets ``solver.initial_overlap``
    ("error" by default, "warn", "shrink")."""
    scene = _blocks(MCC_ELASTIC, MCC_ELASTIC, {"friction": 0.0}, strain=strain, duration=OVERLAP_DURATION,
                    upper_origin_z=0.5 - overlap)
    if option is not None:
        scene["solver"]["initial_overlap"] = option
    return scene


def _check_pushed_out(result, sim) -> list[str]:
    """After the push the overlap is gone but for the penalty's own compliance (below 5 % of it:
    the stack's ~120 N at 0.05 mm over ~20 pairs' springs of 6250 N/mm per pass is ~1e-3 mm,
    2 %), and the push was quasi-static (ALLKE/ALLIE <= 5 %)."""
    out = []
    contact = next(t for t in sim.terms if hasattr(t, "overlap_volume"))
    initial = result.summary["max_penetration"]
    if not contact._pen < 0.05 * initial:
        out.append(f"the parts still overlap by {contact._pen:.3g} mm of the initial {initial:.3g} mm")
    ratio = result.summary["max_ke_ie_ratio"]
    if ratio is None or ratio > 0.05:
        out.append(f"ALLKE/ALLIE reaches {ratio}: the push is not quasi-static")
    return out


def _check_shrink_reported(result, sim) -> list[str]:
    out = []
    if not any("shrink" in w for w in result.summary["warnings"]):
        out.append("the summary does not say that the parts were shrunk")
    contact = next(t for t in sim.terms if hasattr(t, "initial_overlaps"))
    depth = contact.initial_overlaps(sim.model)["max_penetration"]
    if depth > 0:
        out.append(f"the shrunk parts still penetrate by {depth:.3g} mm at the start")
    return out


#: Stick-slip cases: friction coefficient, shear travel of the top wall (mm) against its normal
#: travel; the top wall moves along (SHEAR, 0, -1) normalised, with the smooth step. (With the
#: linear amplitude the wall starts at a finite speed: sampled at every step, the start-up
#: shows 2-5 % energy balance errors; see docs/troubleshooting.md.)
STICK_SLIP_FRICTION = 1.0
STICK_SLIP_SHEAR = 3.0


def _shear_wall(normal_travel):
    d = np.array([STICK_SLIP_SHEAR, 0.0, -1.0])
    total = normal_travel * float(np.linalg.norm(d))
    return {"displacement": {"direction": (d / np.linalg.norm(d)).tolist(), "total": total, "amplitude": "smooth"},
            "friction": STICK_SLIP_FRICTION}


def wall_stick_slip_scene() -> dict:
    """An MCC J2 cube between a fixed bottom wall and a top wall that presses and drags it
    sideways, mu = 1 on both: the walls stick, then the cube slides on one of them."""
    return _cube(MCC, divisions=3, duration=2.0e-5, top=_shear_wall(0.02), bottom={"friction": STICK_SLIP_FRICTION})


def particle_stick_slip_scene() -> dict:
    """An MCC block dragged over its base by a top wall (mu = 1 at the top wall, between the
    particles and at the bottom wall): stick then slip between the block and the base."""
    return _blocks(MCC, MCC, {"friction": STICK_SLIP_FRICTION}, duration=2.0e-5, top_wall=_shear_wall(0.02),
                   bottom_friction=STICK_SLIP_FRICTION, divisions=3)


class AllfdProbe:
    """A force-free term, placed after the others, that reads the friction dissipation ALLFD of
    every term at every step (the history keeps only every ``history_every``-th step)."""

    name = "allfd_probe"

    def __init__(self, terms):
        self.terms = list(terms)
        self.values: list[float] = []

    def bind(self, model) -> None:
        self.values = []

    def stable_dt(self, model) -> float:
        return math.inf

    def apply(self, model, state) -> None:
        self.values.append(sum(t.energies().get("ALLFD", 0.0) for t in self.terms))

    def energies(self) -> dict:
        return {}

    def record(self) -> dict:
        return {}

    def summary(self) -> dict:
        return {}


# -- case-specific checks: run -> list of failures ---------------------------------------------
def _check_allfd(result, sim) -> list[str]:
    probe = [t for t in sim.terms if isinstance(t, AllfdProbe)]
    fd = np.asarray(probe[0].values) if probe else result.history["energy"]["ALLFD"]
    out = []
    if not fd.size or fd[-1] <= 0:
        out.append("no friction dissipation: the case did not slip")
    if np.any(fd < 0):
        out.append(f"ALLFD < 0 at {int(np.sum(fd < 0))} steps (min {fd.min():.3g} mJ): friction created energy")
    drop = np.diff(fd)
    tol = ALLFD_ROUNDOFF * max(abs(float(fd[-1])), 1e-300)
    if np.any(drop < -tol):
        out.append(f"ALLFD decreases at {int(np.sum(drop < -tol))} steps (by up to {-drop.min():.3g} mJ)")
    return out


def _check_penetration_reported(result, sim) -> list[str]:
    pen = result.summary.get("max_penetration", 0.0)
    return [] if pen > 0 else ["the soft contact reported no penetration"]


def _check_isochoric(result, sim) -> list[str]:
    from mpfem.mesh.core import tet_volumes

    v = float(tet_volumes(result.state.x, result.model.geometry.tets).sum())
    v0 = float(result.model.geometry.volume0.sum())
    change = abs(v / v0 - 1.0)
    # elastic volume change sigma_y / (3 K) ~ 0.9 % for MCC: the plastic flow itself adds none
    return [] if change < 0.02 else [f"volume changed by {change:.2%} under isochoric flow"]


def _check_sliver_controls(result, sim) -> list[str]:
    from mpfem.mesh.quality import tet_quality

    model = result.model
    # in the user's numbering, as the summary's controlling element is
    X_user = model.geometry.X[model.user_node_order()]
    flat = np.flatnonzero(tet_quality(X_user, model.user_tets())["dihedral"].min(axis=1) < 5.0)
    ctrl = result.summary.get("controlling_element") or {}
    out = []
    if ctrl.get("element") not in set(int(e) for e in flat):
        out.append(f"controlling element {ctrl.get('element')} is not one of the flat elements {flat.tolist()}")
    if result.summary["dt"] > 0.2 * sliver_free_increment():
        out.append("the increment did not drop for the flat elements")
    return out


#: The mass-scaled sliver case must restore at least this fraction of the target increment: the
#: scaling sees the elements only, and the wall springs on the flat elements' surface nodes
#: then see the scaled (smaller) element increments around them: 0.84 of the target here.
SLIVER_TARGET_FRACTION = 0.8


def _check_sliver_scaled(result, sim) -> list[str]:
    target = sliver_free_increment()
    out = []
    if not result.summary["dt"] >= SLIVER_TARGET_FRACTION * target:
        out.append(f"dt {result.summary['dt']:.4g} s is below {SLIVER_TARGET_FRACTION} of the target {target:.4g} s")
    if not result.summary["added_mass_fraction"] > 0:
        out.append("mass scaling reports no added mass")
    if not result.summary["added_mass_per_part"].get("cube", 0.0) > 0:
        out.append("added mass per part is missing")
    return out


def _check_die_density(result, sim) -> list[str]:
    w = result.history["walls"]
    height = w["top"]["position"][-1, 2] - w["bottom"]["position"][-1, 2]
    rho = 4.0 / 3.0 * math.pi * DIE_RADIUS**3 / (height * (2.0 * DIE_RADIUS) ** 2)
    return [] if rho >= DIE_DENSITY - 1e-6 else [f"relative density only {rho:.3f}"]


# -- the suite ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One stability case: a scene builder, the acceptable outcomes, and its own checks."""

    name: str
    description: str
    scene: Callable[[], dict]
    expect: tuple = ("stable",)
    #: regex the error message must match (case-insensitive) when the outcome is "error"
    error_pattern: str | None = None
    checks: tuple = ()
    contact: bool = False
    #: check initial overlaps with ParticleContact.initial_overlaps before running (report only)
    report_overlaps: bool = False
    #: record ALLFD at every step (``AllfdProbe``)
    probe_allfd: bool = False
    #: an error must come at or before this step ("within a few steps", "before the first step")
    error_by_step: int | None = None
    #: a "stable" run must make at least this many steps (an instability needs them to show)
    min_steps: int = MIN_STABLE_STEPS
    #: run this many more copies with initial velocities perturbed by ROUND_OFF_VELOCITY, and
    #: judge the energy balance by the worst of them all (the row's ``energy_balance_error``;
    #: ``energy_balance_error_ensemble`` has the spread)
    ensemble: int = 0
    notes: str = ""


CASES: tuple[Case, ...] = (
    Case("stiff_E_sigma_1e4", "J2 steel cube, E/sigma_y = 1e4, 5 % compression", lambda: stiff_ratio_scene(1e4)),
    Case("stiff_E_sigma_1e5", "J2 steel cube, E/sigma_y = 1e5, 5 % compression", lambda: stiff_ratio_scene(1e5)),
    Case("stiffness_contrast_200", "200 GPa steel block pressed into a 1 GPa base (contact)",
         stiffness_contrast_scene, contact=True, ensemble=CONTRAST_ENSEMBLE,
         notes="the steel block's top corners chatter against the top wall at dt_safety 0.9: round-off "
               "decides the energy error (1e-5 to 9e-2), so the worst of a round-off ensemble is judged"),
    Case("stiffness_contrast_200_dt06", "the same at dt_safety 0.6: no chatter, every perturbed copy within 1 %",
         lambda: stiffness_contrast_scene(CONTRAST_DT_SAFETY), contact=True, ensemble=CONTRAST_ENSEMBLE),
    Case("near_incompressible_0499", "elastic nu = 0.499 cube, tet4-anp, walls with friction 0.3",
         near_incompressible_scene),
    Case("isochoric_plastic_flow", "perfectly plastic J2 cube to 40 % strain, tet4-anp",
         isochoric_plastic_scene, checks=(_check_isochoric,)),
    Case("stiff_wall_penalty_x1e3", "walls at 1000x the default penalty scale",
         lambda: wall_penalty_scene(STIFF_FACTOR, duration=1.0e-5)),
    Case("soft_wall_penalty_x1e-2", "walls at 0.01x the default penalty scale: penetrates, reports it",
         lambda: wall_penalty_scene(SOFT_FACTOR, duration=SOFT_WALL_DURATION), checks=(_check_penetration_reported,)),
    Case("stiff_contact_penalty_x1e3", "particle contact at 1000x the default penalty scale",
         lambda: particle_penalty_scene(STIFF_FACTOR), contact=True),
    Case("soft_contact_penalty_x1e-2", "particle contact at 0.01x the default penalty scale",
         lambda: particle_penalty_scene(SOFT_FACTOR, duration=SOFT_CONTACT_DURATION), contact=True,
         checks=(_check_penetration_reported,)),
    Case("sliver_elements", "two flat tets (dihedral 2.9 deg): the dt estimate finds them",
         sliver_scene, checks=(_check_sliver_controls,)),
    Case("sliver_mass_scaled", "the same mesh, mass scaling to the sliver-free dt: added mass reported",
         lambda: sliver_scene(sliver_free_increment()), checks=(_check_sliver_scaled,)),
    Case("dt_safety_2", "dt_safety = 2: detected within a few steps", lambda: large_dt_scene(dt_safety=2.0),
         expect=("error",), error_pattern=r"dt_safety", error_by_step=25),
    Case("forced_dt_3x", "forced dt = 3x the stable limit", lambda: large_dt_scene(forced_factor=3.0),
         expect=("error",), error_pattern=r"stable limit", error_by_step=25),
    Case("high_speed_impact", "wall hits a J2 cube at 0.8 c_d (~1000 m/s), default dt_safety 0.9", impact_scene,
         min_steps=IMPACT_MIN_STEPS, notes="10 increments by nature; energy balance checked at every step"),
    Case("high_speed_impact_dt03", "the same impact with dt_safety 0.3",
         lambda: impact_scene(IMPACT_DT_SAFETY), min_steps=3 * IMPACT_MIN_STEPS,
         notes="30 increments by nature; energy balance checked at every step"),
    Case("closed_die_rd095", "J2 granule in a closed die, mu = 0.5, to relative density 0.95", die_scene,
         expect=("stable", "error"), error_pattern=r"element \d+ of part .*(increment|remesh)",
         checks=(_check_die_density,)),
    Case("initial_overlap", "block sunk 0.05 mm into its base at the start", overlap_scene,
         expect=("error",), error_pattern=r"overlap", contact=True, report_overlaps=True, error_by_step=0,
         notes="must be reported before the first step (step 0), not turned into a contact force"),
    Case("initial_overlap_shrink", "the same, solver.initial_overlap = 'shrink': refused (needs ~15 % > 1 %)",
         lambda: overlap_scene(option="shrink"), expect=("error",), error_pattern=r"shrinking .* more than",
         contact=True, error_by_step=0),
    Case("initial_overlap_shrink_small", "a 0.002 mm overlap, 'shrink': both parts shrunk by < 1 %, then squeezed 2 %",
         lambda: overlap_scene(SMALL_OVERLAP, option="shrink", strain=SQUEEZE), contact=True,
         checks=(_check_shrink_reported,)),
    Case("initial_overlap_push", "the same, solver.initial_overlap = 'warn': pushed apart gently",
         lambda: overlap_scene(option="warn"), contact=True, checks=(_check_pushed_out,),
         notes="the initially penetrating pairs' springs ramp up over the first half of the run"),
    Case("stick_slip_walls_mu1", "mu = 1 walls press and drag a cube: ALLFD >= 0 and non-decreasing",
         wall_stick_slip_scene, checks=(_check_allfd,), probe_allfd=True),
    Case("stick_slip_contact_mu1", "mu = 1 between block and base, dragged: ALLFD >= 0, non-decreasing",
         particle_stick_slip_scene, contact=True, checks=(_check_allfd,), probe_allfd=True),
)

CASE_NAMES = tuple(c.name for c in CASES)


def get_case(name: str) -> Case:
    for c in CASES:
        if c.name == name:
            return c
    from mpfem.errors import InputError

    raise InputError("case", f"unknown stability case {name!r}", f"cases are {', '.join(CASE_NAMES)}")


@dataclass
class CaseRun:
    """What ``run_case`` returns: the row, and the run's result or error (for tests)."""

    row: dict
    result: object = None
    error: Exception | None = None
    failures: list = field(default_factory=list)


def _stable_limit(sim) -> float:
    """The increment the solver's own rules allow in the reference configuration (s): element
    bounds and the terms' penalty springs. Scenes use it to size a forced increment; the
    suite's check compares with ``critical_increment`` instead."""
    from mpfem.solver.simulation import penalty_increment

    return min(float(sim.model.element_stable_increments().min()), penalty_increment(sim.model, sim.terms))


def assembled_stiffness(model, x=None):
    """Sparse small-strain stiffness K (3n x 3n, N/mm) of the model's elements at positions x
    (default: the reference), assembled from the tet4 formulas (written here, not the solver's
    kernels): K_e = v B^T C B with grad N from the edge matrix, C isotropic with the material's
    K and mu; for tet4-anp the volumetric part is the nodal one, sum_a K / (4 W_a) w_a w_a^T with
    w_a = sum_e v_e grad N^e (all four nodes of each element e around a), W_a = sum_e v_e."""
    import scipy.sparse as sp

    x = model.geometry.X if x is None else x
    tets = model.geometry.tets
    n, m = model.n_nodes, model.n_elements
    D = np.transpose(x[tets[:, 1:]] - x[tets[:, :1]], (0, 2, 1))  # columns are edges
    vol = np.linalg.det(D) / 6.0
    g = np.zeros((m, 4, 3))
    g[:, 1:, :] = np.linalg.inv(D)  # rows of D^-1 are grad N_1..3
    g[:, 0, :] = -g[:, 1:, :].sum(axis=1)
    K = model.tables.mat_K[model.tables.elem_mat]
    mu = model.tables.mat_mu[model.tables.elem_mat]
    anp = np.zeros(m, dtype=bool)
    for grp in model.groups:
        anp[grp.elem_start:grp.elem_stop] = grp.nodal_pressure
    lam_e = np.where(anp, -2.0 / 3.0 * mu, K - 2.0 / 3.0 * mu)
    eye = np.eye(3)
    # K_e[a i, b j] = v (lam g_ai g_bj + mu (g_aj g_bi + delta_ij g_a . g_b))
    ke = (lam_e[:, None, None, None, None] * np.einsum("eai,ebj->eaibj", g, g)
          + mu[:, None, None, None, None] * (np.einsum("eaj,ebi->eaibj", g, g)
                                             + np.einsum("ij,eab->eaibj", eye, np.einsum("eak,ebk->eab", g, g))))
    ke *= vol[:, None, None, None, None]
    dof = (3 * tets[:, :, None] + np.arange(3)[None, None, :]).reshape(m, 12)
    rows = np.repeat(dof, 12, axis=1).ravel()
    cols = np.tile(dof, (1, 12)).ravel()
    Kmat = sp.csr_matrix((ke.reshape(m, 144).ravel(), (rows, cols)), shape=(3 * n, 3 * n))
    if anp.any():
        e_idx = np.flatnonzero(anp)
        W = np.bincount(tets[e_idx].ravel(), weights=np.repeat(vol[e_idx], 4), minlength=n)
        # w_a[b j] = sum over elements e around a (a in e) of v_e g^e_bj
        a_of = np.repeat(tets[e_idx], 12, axis=1).ravel()  # node a of each entry
        d_of = np.tile(dof[e_idx], (1, 4)).ravel()
        val = np.tile((vol[e_idx, None, None] * g[e_idx]).reshape(-1, 12), (1, 4)).ravel()
        w = sp.csr_matrix((val, (a_of, d_of)), shape=(n, 3 * n))
        node_K = np.zeros(n)
        node_K[tets[e_idx].ravel()] = np.repeat(K[e_idx], 4)
        scale = np.divide(node_K, 4.0 * W, out=np.zeros(n), where=W > 0)
        Kmat = Kmat + w.T @ sp.diags(scale) @ w
    return Kmat


def wall_springs(model, terms):
    """Sparse 3n x 3n stiffness of the plane walls' penalty springs k n n^T on the nodes that
    touch them in the reference configuration (gap 0): what the first increment sees."""
    import scipy.sparse as sp

    n = model.n_nodes
    rows, cols, vals = [], [], []
    tol = 1e-9 * float(np.linalg.norm(np.ptp(model.geometry.X, axis=0)))
    for term in terms:
        point = getattr(term, "point0", getattr(term, "point", None))
        normal = getattr(term, "normal", None)
        if point is None or normal is None or not hasattr(term, "penalty_springs"):
            continue
        nodes, k = term.penalty_springs(model)
        on = np.abs((model.geometry.X[nodes] - point) @ normal) <= tol
        for a, ka in zip(nodes[on], k[on]):
            block = ka * np.outer(normal, normal)
            for i in range(3):
                for j in range(3):
                    rows.append(3 * a + i)
                    cols.append(3 * a + j)
                    vals.append(block[i, j])
    return sp.csr_matrix((vals, (rows, cols)), shape=(3 * n, 3 * n))


def critical_increment(model, terms=()) -> float:
    """2 / sqrt(lambda_max(M^-1 (K + S))) (s) of the reference configuration: K from
    ``assembled_stiffness``, S the touching walls' springs, M the lumped (scaled) masses, the
    largest eigenvalue by scipy eigsh, reduced by the linear bulk viscosity as the solver does
    (sqrt(1 + b1^2) - b1). Particle-contact springs are left out (the bound is then the
    elements' and the walls' only)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla

    s = sp.diags(np.repeat(1.0 / np.sqrt(model.masses.mass), 3))
    A = s @ (assembled_stiffness(model) + wall_springs(model, terms)) @ s
    lam = float(sla.eigsh(A, k=1, which="LA", return_eigenvectors=False, tol=1e-12)[0])
    b1 = model.bulk_viscosity[0]
    return 2.0 / math.sqrt(lam) * (math.sqrt(1.0 + b1 * b1) - b1)


def _finite(history) -> bool:
    def walk(d):
        for v in d.values():
            if isinstance(v, dict):
                if not walk(v):
                    return False
            elif isinstance(v, np.ndarray) and v.dtype.kind == "f" and not np.all(np.isfinite(v)):
                return False
        return True

    return walk(history)


def run_case(case: Case | str) -> CaseRun:
    """Run one case; the row has ``case``, ``outcome``, ``message``, ``energy_balance_error``,
    ``steps``, ``wall_s``, and ``expected``, ``passed``, ``elements``, ``dt``, ``dt_limit`` (the
    critical increment of ``critical_increment``),
    ``added_mass_fraction``, ``max_penetration``, ``min_element_quality``,
    ``controlling_element``, ``initial_overlap`` (where asked)."""
    from mpfem.scene import Scene

    case = get_case(case) if isinstance(case, str) else case
    t0 = time.perf_counter()
    row = {"case": case.name, "description": case.description, "expected": "|".join(case.expect)}
    out = CaseRun(row=row)
    sim_dt_limit = None
    try:
        # an overlap check before the first step may come as an InputError from building the run
        sim = Scene.from_dict(copy.deepcopy(case.scene())).simulation()
        row["elements"] = sim.model.n_elements
        if case.report_overlaps:
            from mpfem.contact.penalty import ParticleContact

            for term in sim.terms:
                if isinstance(term, ParticleContact):
                    row["initial_overlap"] = term.initial_overlaps(sim.model)
        if case.probe_allfd:
            sim.terms.append(AllfdProbe(sim.terms))
        sim._start()  # step 0, so that the limit sees the springs acting at the first increment
        sim_dt_limit = _stable_limit(sim)
        result = sim.run()
    except MpfemError as exc:
        out.error = exc
        row.update(outcome="error", message=str(exc), steps=getattr(exc, "step", 0), energy_balance_error=None)
    else:
        out.result = result
        s = result.summary
        sim_dt_limit = critical_increment(sim.model, sim.terms)
        failures = []
        energy_error = s["energy_balance_error"]
        if case.ensemble:
            energy_error, row["energy_balance_error_ensemble"] = _ensemble_energy_error(case, energy_error, failures)
        if s["steps"] < case.min_steps and not s.get("stopped_by"):
            failures.append(f"only {s['steps']} steps (< {case.min_steps}): too short to show an instability")
        if not _finite(result.history):
            failures.append("non-finite values in the history")
        if not energy_error < ENERGY_TOLERANCE:
            failures.append(f"energy balance error {energy_error:.3%} >= {ENERGY_TOLERANCE:.0%}"
                            + (" (worst of the round-off ensemble)" if case.ensemble else ""))
        if not s["min_element_quality"] > 0:
            failures.append(f"an element is inverted at the end (quality {s['min_element_quality']:.3g})")
        if sim.forced_dt is None and sim.dt_safety <= 1.0 and not s["dt"] <= sim_dt_limit * (1 + DT_SLACK):
            failures.append(f"first increment {s['dt']:.3g} s exceeds the critical one {sim_dt_limit:.3g} s "
                            "(eigsh of the assembled M^-1 K)")
        for check in case.checks:
            failures.extend(check(result, sim))
        out.failures = failures
        row.update(outcome="fail" if failures else "stable",
                   message="; ".join(failures) if failures else "; ".join(s["warnings"]),
                   steps=s["steps"], energy_balance_error=energy_error, dt=s["dt"],
                   dt_limit=sim_dt_limit, added_mass_fraction=s["added_mass_fraction"],
                   max_penetration=s["max_penetration"], min_element_quality=s["min_element_quality"],
                   controlling_element=s["controlling_element"], warnings=list(s["warnings"]))
    row["wall_s"] = time.perf_counter() - t0
    ok = row["outcome"] in case.expect
    if ok and row["outcome"] == "error" and case.error_pattern:
        ok = re.search(case.error_pattern, row["message"], flags=re.IGNORECASE) is not None
    if ok and row["outcome"] == "error" and case.error_by_step is not None:
        ok = (row["steps"] or 0) <= case.error_by_step
    row["passed"] = bool(ok)
    return out


def perturbed_energy_error(case: Case, seed: int) -> float:
    """Energy balance error of ``case`` run with its initial velocities perturbed by
    ROUND_OFF_VELOCITY (Gaussian, ``seed``, drawn in the user's node numbering so that the same
    seed perturbs the same node renumbered or not). An ``MpfemError`` propagates."""
    from mpfem.scene import Scene

    sim = Scene.from_dict(copy.deepcopy(case.scene())).simulation()
    model = sim.model
    kick = ROUND_OFF_VELOCITY * np.random.default_rng(seed).standard_normal(model.initial_velocity.shape)
    node_user = model.numbering.node_user
    model.initial_velocity += kick if node_user is None else kick[node_user]
    return float(sim.run().summary["energy_balance_error"])


def _ensemble_energy_error(case: Case, error: float, failures: list) -> tuple[float, dict]:
    """(the worst energy balance error, the spread) over the run as built
    (``error``) and ``case.ensemble`` perturbed copies; a copy that stops with an error is a failure."""
    errors = [error]
    for seed in range(case.ensemble):
        try:
            errors.append(perturbed_energy_error(case, seed))
        except MpfemError as exc:
            failures.append(f"round-off copy {seed} stopped: {exc}")
    e = np.asarray(errors)
    spread = {"runs": int(e.size), "min": float(e.min()), "median": float(np.median(e)), "max": float(e.max()),
              "above_tolerance": int(np.sum(e >= ENERGY_TOLERANCE))}
    return spread["max"], spread


def stability_rows(names=None) -> list[dict]:
    """Rows of ``run_case`` for the named cases (default: all)."""
    return [run_case(get_case(n) if isinstance(n, str) else n).row for n in (names or CASE_NAMES)]


ROW_COLUMNS = ("case", "outcome", "passed", "steps", "energy_balance_error", "wall_s", "message")


def format_rows(rows: list[dict], width: int = 110) -> str:
    """The suite as a plain-text table (long messages wrapped under their row)."""
    import textwrap

    head = f"{'case':<28} {'outcome':<7} {'pass':<5} {'steps':>7} {'E err':>9} {'wall s':>7}  message"
    indent = len(head) - len("message")
    lines = [head, "-" * max(len(head), width)]
    for r in rows:
        err = r.get("energy_balance_error")
        err_s = f"{err:9.2e}" if isinstance(err, float) else f"{'-':>9}"
        msg = textwrap.wrap(r.get("message") or "", max(20, width - indent)) or [""]
        lines.append(f"{r['case']:<28} {r['outcome']:<7} {'yes' if r['passed'] else 'NO':<5} {r['steps']:>7} "
                     f"{err_s} {r['wall_s']:7.2f}  {msg[0]}")
        lines.extend(" " * indent + m for m in msg[1:])
    return "\n".join(lines)
