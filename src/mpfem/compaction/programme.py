"""Loading programmes of the wall cell: steps that run in order in one continuous simulation.

A programme is a list of steps (``ProgrammeStep``). Each step becomes, when it starts, a
*segment* of the cell's diagonal Hencky strains E_i (wall strains, negative in compaction):

* strain-controlled (``to_density``, ``to_strain``): the strains go from their value at the
  start E_s to E_s + dE with the smooth step s(r) = 10 r^3 - 15 r^4 + 6 r^5, r = (t - t_s)/T
  (zero wall velocity at both ends);
* stress-controlled (``to_stress``, ``unload``): the strains move along the direction d at the
  constant rate q = |dE_cap| / T after a smooth ramp of duration tau,

      E(t) = E_s + d q R(t - t_s),  R(u) = tau S(u/tau) for u < tau, tau/2 + (u - tau) after,
      S(r) = 5/2 r^4 - 3 r^5 + r^6  (the integral of the smooth step, S(1) = 1/2),

  and the segment ends as soon as the stress reaches the target (checked at every increment by
  ``ProgrammeControl``, a solver term) or, failing that, at the cap dE_cap (the density or
  strain limit of the step), which ends the whole programme with ``stopped_by`` naming it.

``unload`` moves the axial walls back (the lateral walls hold: the same lateral constraint) and
ends when the axial stress falls to ``UNLOAD_END_FRACTION`` of its value at the start of the
step; after an isostatic step all walls move back and the mean stress is the measure. This is
a displacement-controlled retreat with a stop condition on the reaction (no feedback loop):
the measured curve is the quasi-static unloading curve as long as the retreat is slow, and its
first part gives the unloading modulus.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from mpfem.amplitude import SMOOTH_STEP_PEAK, smooth_step
from mpfem.errors import InputError

#: Highest relative density a ``to_density`` target may ask for: beyond 1 the solid itself
#: compresses elastically (10 % volume strain needs ~0.1 K, e.g. 144 MPa for the thesis
#: particle, far above the thesis's 155 MPa axial stress at full density).
MAX_TARGET_DENSITY = 1.1
#: Default density cap of a stress-controlled loading step: the step gives up there (5 % elastic
#: volume strain of the solid, ~70 MPa of pressure for the thesis particle beyond full density).
DEFAULT_DENSITY_CAP = 1.05
#: Default loading time (s) per unit of |ln(V/V0)| (or axial strain, whichever is larger).
#: Chosen on the default packing so that ALLKE/ALLIE stays below 5 % (docs/compaction.md).
DEFAULT_TIME_PER_VOLUME_STRAIN = 1.5e-3
#: ... or, in a larger cell, this many wave transits of the mass-scaled cell per unit strain,
#: whichever is longer: the kinetic energy of a loading at speed L / T grows with the cell
#: (ALLKE/ALLIE 0.6 % on the default 27 granules, 4.4 % on 216 at the same time per strain,
#: issue #15). 390 transits is the default packing's 1.5e-3 s (one transit 3.8e-6 s: cell
#: 2.76 mm, median edge 0.16 mm at the 2e-7 s target), so the default job keeps its duration.
TRANSITS_PER_VOLUME_STRAIN = 390.0
#: Contact-aware selective mass scaling (solver.contact_mass) makes the cell heavier during the
#: run by about this fraction of the mass-scaled model's mass per unit of the contact penalty
#: scale f (the added mass sizes the nodes for their springs, k ~ f, and both it and the
#: elements' scaled mass grow as the target increment squared): measured 1.37 at f = 1.25 on the
#: default job (1.10 per unit), 11.9 at f = 10 (1.19), 1.12 at f = 1.25 on 1,000 particles
#: (0.90). A wave crosses a cell of mass (1 + a) M in sqrt(1 + a) times the transit of M.
CONTACT_MASS_PER_PENALTY_SCALE = 1.1
#: Whether the transit of the loading-time rule counts that expected contact mass. Without it
#: the kinetic energy of the loading, most of it the walls' affine motion ((1/6) M v^2 for a
#: uniform column, M with the contact mass), is 1 + a times what the rule was set for. On the
#: default job (benchmarks/bench_quasi_static.py, docs/compaction.md "Loading time") counting it
#: takes 7 216 steps instead of 4 716 (1.53x), ALLKE/ALLIE (2nd half) 0.64 % instead of 1.29 %,
#: and Sigma_a against a run loaded 4x as slowly +6.7 / +0.5 / -0.5 / -2.0 % at rho 0.6 / 0.7 /
#: 0.8 / 0.85 instead of +9.4 / +3.8 / +1.8 / +0.3 % (at 0.8-0.85 the runs scatter by 1-2 %
#: whatever the rate). At the shipped rule 216 particles (390 transits, ALLKE/ALLIE 2.69 %, 2.47 %
#: of it affine) are within 0.07 % of their 2x run at rho 0.8-0.85 and 1.5 % at 0.7: what
#: grows with the cell is the affine part against a softer packing's ALLIE, not the dynamics
#: (the summary's max_affine_ke_ie_ratio / max_fluctuation_ke_ie_ratio, compaction.quasi_static).
#: Off, so that the default job keeps its steps and the identified hardening
#: table its curve; the choice is the lead's (issue 15): True lengthens every selectively
#: scaled job by sqrt(1 + a) where the transit term wins.
COUNT_CONTACT_MASS_IN_TRANSIT = False
#: An unloading step ends when the axial (iso: mean) stress has fallen to this fraction of its
#: value at the start of the step: zero up to the ~1 % stress noise of a quasi-static run.
UNLOAD_END_FRACTION = 0.01
#: The stop conditions see the cell's stresses averaged exponentially over about this many
#: increments: the penalty springs ring at periods of a few increments (several MPa on a stiff
#: wall), while a quasi-static step changes the stress by well under 1 % in 20 of its
#: thousands of increments. The lag this adds is 20 increments of wall travel.
STRESS_FILTER_INCREMENTS = 20
#: Ramp of a stress-controlled loading step, as a fraction of its planned time (to the cap):
#: long enough to avoid a velocity jump at the start, short against the step.
LOAD_RAMP_FRACTION = 0.05
#: The ramp of an unloading step lasts at most this fraction of its planned time.
UNLOAD_MAX_RAMP = 0.5
#: The unloading modulus is the least-squares slope of axial Cauchy stress over axial strain on
#: the rows of the unloading curve whose stress lies in this band of the start stress (the
#: "first part" of the curve, past the reversal transient at the very top).
UNLOADING_FIT_BAND = (0.5, 0.95)
#: The tangent-moduli probe (``probe = "moduli"``, compaction.moduli): the size of each
#: normal strain probe (Hencky, +/-), small against the 0.2 % yield strain of the particle
#: (40 / 1300 = 3 %) and against any loading step.
PROBE_STRAIN = 1.0e-4
#: Each probe stage moves the strains over this many (bounding) wave transits of the cell with
#: the smooth step (quasi-static: the cell follows it), then holds them this many transits; the
#: stress of the stage is the mean over the second half of the hold (compaction.moduli).
PROBE_RAMP_TRANSITS = 20.0
PROBE_HOLD_TRANSITS = 40.0
#: The strain offsets the probe visits in order, in units of the probe strain, per Voigt
#: component j (0-2 normal Hencky, 3-5 engineering shear yz, zx, xy): a first hold at the start
#: strains (the state settles from the loading step before any probe), then +h e_j, -h e_j, back
#: to the start (sequential central differences about one state). The wall cell runs the
#: settle and normal stages only (``PROBE_NORMAL_STAGES``), the periodic cell all of them.
PROBE_STAGES = ((0.0, 0),
                (1.0, 0), (-1.0, 0), (0.0, 0), (1.0, 1), (-1.0, 1), (0.0, 1), (1.0, 2), (-1.0, 2), (0.0, 2),
                (1.0, 3), (-1.0, 3), (0.0, 3), (1.0, 4), (-1.0, 4), (0.0, 4), (1.0, 5), (-1.0, 5), (0.0, 5))
PROBE_NORMAL_STAGES = 10



@dataclass
class ProgrammeStep:
    """One step of a loading programme (one ``[[step]]`` table of a compaction file).

    ``path``: "closed-die", "iso", "sr=R", or a diagonal strain-rate ratio [r_x, r_y, r_z]
    (compressive positive); ``to_density`` (relative density), ``to_strain`` (axial Hencky
    strain from the initial box, compressive positive), ``to_stress`` (axial Cauchy stress,
    MPa, compressive positive); or ``unload = True``. ``duration`` (s): the time of the step
    (strain targets) or of the step run to its cap (stress targets); None for the default
    rate. ``max_density``: the cap of a stress-controlled loading step.
    """

    path: str | list | None = None
    to_density: float | None = None
    to_strain: float | None = None
    to_stress: float | None = None
    unload: bool = False
    duration: float | None = None
    max_density: float = DEFAULT_DENSITY_CAP
    probe: str | None = None  # "moduli": the tangent-moduli probe (compaction.moduli)
    probe_strain: float = PROBE_STRAIN

    def check(self, where: str | None) -> "ProgrammeStep":
        """Validate; ``where`` is "step[i]" in a programme, None for a plain run (whose keys
        are then named as the command-line options, e.g. --to-density)."""
        targets = [k for k in ("to_density", "to_strain", "to_stress") if getattr(self, k) is not None]
        if self.probe is not None:
            if self.probe != "moduli":
                raise InputError(field(where, "probe"), f"unknown probe {self.probe!r}", 'probe = "moduli"')
            if targets or self.unload:
                raise InputError(field(where, "probe"), "a probe step takes no target and no unload",
                                 "put the probe on a step of its own")
            if not 0 < self.probe_strain < 0.01:
                raise InputError(field(where, "probe_strain"), f"{self.probe_strain} must lie in (0, 0.01)")
            return self
        if self.unload:
            if targets:
                raise InputError(field(where, "unload"), f"an unloading step takes no target (got {targets[0]})",
                                 "put the target on a step of its own")
            return self
        if len(targets) != 1:
            raise InputError(where or "target", "needs exactly one of to_density, to_strain, to_stress "
                             f"(got {targets or 'none'})", "or unload = true")
        if self.path is None:
            raise InputError(field(where, "path"), "is required on a loading step", "e.g. path = \"closed-die\"")
        rates(self.path, field(where, "path"))
        if self.to_density is not None and not 0 < self.to_density <= MAX_TARGET_DENSITY:
            raise InputError(field(where, "to_density"), f"{self.to_density} must lie in (0, {MAX_TARGET_DENSITY}]")
        if self.to_strain is not None and not 0 < self.to_strain < 3:
            raise InputError(field(where, "to_strain"), f"axial strain {self.to_strain} must lie in (0, 3)")
        if self.to_stress is not None and not self.to_stress > 0:
            raise InputError(field(where, "to_stress"), "the target axial stress must be positive (MPa)")
        if self.duration is not None and not self.duration > 0:
            raise InputError(field(where, "duration"), "must be a positive time (s)")
        if not 0 < self.max_density <= MAX_TARGET_DENSITY:
            raise InputError(field(where, "max_density"), f"must lie in (0, {MAX_TARGET_DENSITY}]")
        return self

    def label(self) -> str:
        if self.probe is not None:
            return f"probe {self.probe}"
        if self.unload:
            return "unload"
        target = next(f"{k}={getattr(self, k):g}" for k in ("to_density", "to_strain", "to_stress")
                      if getattr(self, k) is not None)
        return f"{path_name(self.path)} {target}"


def field(where: str | None, key: str) -> str:
    """The name of a step's key in messages: "step[i].key", or "--key" for a plain run."""
    return f"--{key.replace('_', '-')}" if where is None else f"{where}.{key}"


def cell_transit_time(lengths, edge: float, E: float, nu: float, density: float, target_dt: float | None,
                      dt_safety: float = 0.9) -> float:
    """Time (s) a dilatational wave takes across the cell (L = cube root of its volume, mm): at
    the unscaled speed c_d = sqrt(E (1 - nu) / ((1 + nu) (1 - 2 nu) rho)), or under mass
    scaling to ``target_dt`` at the scaled speed ~ dt_safety h / target_dt (an element of size
    h then takes target_dt / dt_safety to cross), whichever is slower; ``edge`` h the median tet edge."""
    L = float(np.prod(lengths)) ** (1.0 / 3.0)
    c_d = math.sqrt(E * (1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu) * density))
    c = c_d if not target_dt else min(c_d, dt_safety * edge / target_dt)
    return L / c


def _densifying_span(step, r, rd: float, density: float, key: str, what: str, fix: str, where) -> np.ndarray:
    """Wall-strain span -lam r (r the step's rates, compressive positive) that takes the cell from
    relative density ``rd`` to ``density`` at constant solid volume: rd exp(lam sum r) = density.
    ``key``/``what`` name the target in messages (to_density "target", max_density "cap")."""
    k = -float(np.sum(r))
    if k >= 0:
        raise InputError(field(where, "path"), f"path {path_name(step.path)} does not densify", fix)
    if not density > rd:
        raise InputError(field(where, key), f"{what} {density} is not above the density {rd:.4f} at the start of "
                         "the step")
    lam = math.log(rd / density) / k  # > 0
    return -lam * r


def path_name(path) -> str:
    """The thesis name of a path ('Closed die', 'SR 1/3', ...) or 'rates [a, b, c]'."""
    from mpfem.compaction.path import LoadingPath

    if isinstance(path, (list, tuple)):
        return "rates [" + ", ".join(f"{float(c):g}" for c in path) + "]"
    return LoadingPath.parse(path).name


def rates(path, where: str = "path", axial_axis: int = 2) -> np.ndarray:
    """Diagonal strain-rate ratio (3,), compressive positive, of a path."""
    from mpfem.compaction.path import LoadingPath

    if isinstance(path, (list, tuple)):
        if len(path) != 3 or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in path):
            raise InputError(where, f"{path!r} is not a strain-rate ratio [r_x, r_y, r_z]", "e.g. [0.5, 0.5, 1.0]")
        r = np.asarray(path, dtype=np.float64)
        if not np.all(np.isfinite(r)) or not np.any(r):
            raise InputError(where, f"{path!r} must be finite and not all zero")
        return r
    if not isinstance(path, str):
        raise InputError(where, f"{path!r} is not a path", "closed-die, iso, sr=R or [r_x, r_y, r_z]")
    try:
        sr = LoadingPath.parse(path).strain_ratio
    except InputError as exc:
        raise InputError(where, exc.problem, exc.fix) from None
    r = np.full(3, sr)
    r[axial_axis] = 1.0
    return r


@dataclass
class Segment:
    """The strains' motion during one step (see the module docstring). Strains are wall
    strains (negative in compaction); ``stop`` is None (strain-controlled), "stress" (loading
    until the axial stress reaches ``target``) or "unload" (until the measure falls to
    ``target``); ``measure`` is "axial" or "mean"."""

    index: int
    t_start: float
    strain_start: np.ndarray
    span: np.ndarray  # dE (strain-controlled) or dE_cap (stress-controlled)
    duration: float
    stop: str | None = None
    target: float = 0.0
    measure: str = "axial"
    ramp: float = 0.0
    cap: str = ""  # what the cap of a stress-controlled segment is, for messages
    t_end: float | None = None
    strain_end: np.ndarray | None = None
    stress_start: float = 0.0  # the measure (MPa) when the segment started
    #: a probe segment (stop "probe"): per stage [sum of the Voigt stress (6, compressive
    #: positive) over the first and the second quarter of the hold's second half, their counts]
    #: (compaction.moduli); ``ramp`` its ramp time, ``target`` the probe strain, ``duration``
    #: the whole probe, ``stages`` how many of PROBE_STAGES it runs
    probe: list | None = None
    stages: int = PROBE_NORMAL_STAGES

    def probe_stage(self, t: float) -> tuple[int, float]:
        """(stage index, fraction of the stage's hold elapsed; < 0 while ramping) at time t."""
        stage_time = self.duration / self.stages
        u = min(max(t - self.t_start, 0.0), self.duration * (1.0 - 1e-12))
        k = int(u // stage_time)
        return k, (u - k * stage_time - self.ramp) / (stage_time - self.ramp)

    def probe_offset(self, k: int) -> np.ndarray:
        """(6,) Voigt strain offset of probe stage k (normal Hencky, engineering shear)."""
        amount, axis = PROBE_STAGES[k] if k >= 0 else (0.0, 0)
        return self.target * amount * np.eye(6)[axis]

    def _probe_strain(self, t: float) -> np.ndarray:
        """(6,) the probe's Voigt strain offset at time t (smooth step from stage to stage)."""
        u = max(t - self.t_start, 0.0)
        k, _ = self.probe_stage(t)
        stage_time = self.duration / self.stages
        r = min((u - k * stage_time) / self.ramp, 1.0)
        before, after = self.probe_offset(k - 1), self.probe_offset(k)
        return before + (after - before) * smooth_step(r)

    def shear(self, t: float) -> np.ndarray:
        """(3,) engineering shear strains (yz, zx, xy) of the cell: the probe's, 0 elsewhere."""
        return self._probe_strain(t)[3:] if self.stop == "probe" else np.zeros(3)

    def strain(self, t: float) -> np.ndarray:
        u = max(t - self.t_start, 0.0)
        if self.stop == "probe":
            return self.strain_start + self._probe_strain(t)[:3]
        if self.stop is None:
            return self.strain_start + self.span * smooth_step(u / self.duration)
        return self.strain_start + self.span * min(self.travel(u), 1.0)

    def travel(self, u: float) -> float:
        """Fraction of the cap span travelled after u s at rate 1/duration with the ramp."""
        tau = self.ramp
        if u < tau:
            r = u / tau
            R = tau * r**4 * (2.5 - 3.0 * r + r * r)
        else:
            R = 0.5 * tau + (u - tau)
        return R / self.duration

    def end_time(self) -> float:
        """Time at which the segment reaches its end (strain-controlled) or its cap."""
        if self.stop in (None, "probe"):
            return self.t_start + self.duration
        return self.t_start + self.duration + 0.5 * self.ramp

    def peak_rate(self) -> np.ndarray:
        """Largest |dE_i/dt| (1/s) of the segment."""
        if self.stop == "probe":  # the largest move, +h to -h (2 h), over one ramp
            return np.full(3, 2.0 * self.target * SMOOTH_STEP_PEAK / self.ramp)
        factor = SMOOTH_STEP_PEAK if self.stop is None else 1.0
        return np.abs(self.span) * factor / self.duration


class Programme:
    """The steps of a loading programme and the segment now running; ``strain(t)`` (3,) gives
    the cell's wall strains at any time of the run (a finished programme holds its strains)."""

    def __init__(self, steps: list[ProgrammeStep], rd0: float, E_solid: float, axial_axis: int = 2,
                 plain: bool = False, time_per_volume_strain: float = DEFAULT_TIME_PER_VOLUME_STRAIN,
                 probe_inertia_factor: float = 1.0):
        """``plain``: a one-step run from the command line (messages name --options);
        ``time_per_volume_strain`` (s): the default loading time per unit strain of a step;
        ``probe_inertia_factor``: the probe's stages are this many times longer (sqrt(1 + a),
        a the mass selective mass scaling is expected to add: ``probe_times``)."""
        self.time_per_volume_strain = float(time_per_volume_strain)
        self.probe_inertia_factor = float(probe_inertia_factor)
        self.steps = steps
        self.plain = plain
        self.rd0 = float(rd0)
        self.E_solid = float(E_solid)
        self.axial_axis = int(axial_axis)
        self.segments: list[Segment] = []
        self.finished_at: float | None = None
        #: why the programme ended early (None: it ran every step)
        self.stopped_by: str | None = None
        self.last_loading: ProgrammeStep | None = None
        #: the probe runs the shear stages too (a cell that shears: the periodic one)
        self.probe_shear = False
        self._strain_at = None  # (t, segment, strain) of the last ``strain`` call
        self.start_step(0, 0.0, np.zeros(3), 0.0, 0.0)

    # -- planning ---------------------------------------------------------------------------
    def density(self, strain: np.ndarray) -> float:
        """Relative density of the cell at wall strains E (solid volume conserved)."""
        return self.rd0 * math.exp(-float(np.sum(strain)))

    def start_step(self, index: int, t: float, strain: np.ndarray, axial_stress: float, mean_stress: float) -> None:
        step = self.steps[index]
        a = self.axial_axis
        where = None if self.plain else f"step[{index}]"
        if step.probe is not None:
            ramp, hold = self.probe_times()
            stages = len(PROBE_STAGES) if self.probe_shear else PROBE_NORMAL_STAGES
            seg = Segment(index, t, strain.copy(), np.zeros(3), stages * (ramp + hold), stop="probe",
                          target=step.probe_strain, ramp=ramp, stress_start=axial_stress,
                          probe=[[[0.0] * 6, 0, [0.0] * 6, 0] for _ in range(stages)], stages=stages)
        elif step.unload:
            prev = self.last_loading
            iso = prev is not None and not isinstance(prev.path, (list, tuple)) and path_name(prev.path) == "Iso"
            direction = np.ones(3) if iso else np.eye(3)[a]
            stress = mean_stress if iso else axial_stress
            # cap: back to the initial box along the retreat direction
            reach = float(np.max(-strain[direction > 0])) if np.any(direction > 0) else 0.0
            if not stress > 0 or reach <= 0:
                raise InputError(field(where, "unload"), "there is no compressive load to take off here",
                                 "put the unloading step after a loading step")
            span = direction * reach
            duration = step.duration or self.time_per_volume_strain * reach
            # ramp: the time to retreat the solid's own elastic strain at that stress at full rate
            ramp = min(stress / self.E_solid * duration / reach, UNLOAD_MAX_RAMP * duration)
            seg = Segment(index, t, strain.copy(), span, duration, stop="unload", target=UNLOAD_END_FRACTION * stress,
                          measure="mean" if iso else "axial", ramp=ramp, cap="the initial box",
                          stress_start=stress)
        else:
            self.last_loading = step
            r = rates(step.path, field(where, "path"), a)
            rd = self.density(strain)
            if step.to_density is not None:
                span = _densifying_span(step, r, rd, step.to_density, "to_density", "target",
                                        "give to_strain instead", where)
                stop = None
            elif step.to_strain is not None:
                if r[a] == 0:
                    raise InputError(field(where, "to_strain"), "the path does not strain the axial direction",
                                     "give to_density instead")
                lam = (step.to_strain + strain[a]) / r[a]
                if not lam > 0:
                    raise InputError(field(where, "to_strain"), f"axial strain {step.to_strain} is already passed "
                                     f"({-strain[a]:.4f} at the start of the step)")
                span, stop = -lam * r, None
            else:
                span = _densifying_span(step, r, rd, step.max_density, "max_density", "cap",
                                        "a stress target needs a path that compacts", where)
                stop = "stress"
            dlnV = abs(float(np.sum(span)))
            duration = step.duration or self.time_per_volume_strain * max(dlnV, abs(float(span[a])))
            seg = Segment(index, t, strain.copy(), span, duration, stop=stop, target=step.to_stress or 0.0,
                          ramp=LOAD_RAMP_FRACTION * duration,
                          cap=f"the density cap max_density = {step.max_density:g}", stress_start=axial_stress)
        self.segments.append(seg)

    def probe_times(self) -> tuple[float, float]:
        """(ramp, hold) time (s) of one probe stage: PROBE_RAMP_TRANSITS and PROBE_HOLD_TRANSITS
        wave transits, a transit bounded by the loading time per unit strain over
        TRANSITS_PER_VOLUME_STRAIN (equal in a large cell, longer than a transit in a small one),
        times ``probe_inertia_factor``: with selective mass scaling the contact zones carry the
        mass a (over the model's) that the contacts are expected to add, and a wave crosses the
        cell sqrt(1 + a) times slower. Measured (one elastic sphere, sc, walls cell, contact 2.5,
        walls 5, 2.28x the mass added by the probe; tests/compaction/test_moduli.py): bulk
        response 1258 MPa, asymmetry 2.0 %, relaxation 1.0 % with stages of the plain transits,
        1508 MPa, 0.42 %, 1.7e-4 with sqrt(1 + 2.28) = 1.81x, the same 1508 MPa with 2.5x and
        4x, and without selective scaling (springs-limited increment)."""
        transit = self.probe_inertia_factor * self.time_per_volume_strain / TRANSITS_PER_VOLUME_STRAIN
        return PROBE_RAMP_TRANSITS * transit, PROBE_HOLD_TRANSITS * transit

    @property
    def probing(self) -> bool:
        """Whether the segment running now is a probe (``observe`` then takes the stresses)."""
        return self.current.stop == "probe" and self.finished_at is None

    def observe(self, t: float, sigma: np.ndarray) -> None:
        """Accumulate the cell's Voigt Cauchy stress (6,: normal, then yz, zx, xy; MPa,
        compressive positive, i.e. -sigma) during the second half of each probe stage's hold
        (two windows: the relaxation check)."""
        seg = self.current
        if not self.probing:
            return
        k, r = seg.probe_stage(t)
        if r < 0.5:
            return
        rec = seg.probe[k]
        w = 0 if r < 0.75 else 2
        rec[w] = [a + float(b) for a, b in zip(rec[w], sigma)]
        rec[w + 1] += 1

    def estimated_duration(self) -> float:
        """A bound on the programme's time (s): the first segment exactly, each later step at its
        longest (loading from the initial density; unloading back to the initial box). The
        programme ends the run; this sizes the solver's time limit and the progress bar."""
        return self.segments[0].end_time() + sum(self._time_bound(s) for s in self.steps[1:])

    def _time_bound(self, step: ProgrammeStep) -> float:
        worst_lnv = math.log(MAX_TARGET_DENSITY / self.rd0)
        if step.probe is not None:
            return len(PROBE_STAGES) * sum(self.probe_times()) * (1.0 + LOAD_RAMP_FRACTION)  # margin: ends inside
        if step.unload:  # the planned time plus the longest ramp (half of it)
            return (1.0 + UNLOAD_MAX_RAMP) * (step.duration or DEFAULT_TIME_PER_VOLUME_STRAIN * worst_lnv)
        r = rates(step.path, "path", self.axial_axis)
        k = max(abs(float(np.sum(r))), 1e-12)
        ra = abs(float(r[self.axial_axis]))
        if step.to_strain is not None:
            axial = step.to_strain
            lnv = axial * k / max(ra, 1e-12)
        else:
            lnv = math.log(max(step.to_density or step.max_density, self.rd0) / self.rd0)
            axial = lnv * ra / k
        planned = step.duration or DEFAULT_TIME_PER_VOLUME_STRAIN * max(lnv, axial)
        return planned * (1.0 + LOAD_RAMP_FRACTION)

    # -- running ----------------------------------------------------------------------------
    @property
    def current(self) -> Segment:
        return self.segments[-1]

    def strain(self, t: float) -> np.ndarray:
        """(3,) the cell's wall strains at time t, read-only: computed once for all the calls of
        an increment (the moving walls, the cell's stresses) at the same time and segment."""
        seg = self.current
        if self.finished_at is not None:
            t = min(t, self.finished_at)
        at = self._strain_at
        if at is not None and at[0] == t and at[1] is seg:
            return at[2]
        strain = seg.strain(t)
        strain.flags.writeable = False
        self._strain_at = (t, seg, strain)
        return strain

    def shear(self, t: float) -> np.ndarray:
        """(3,) the cell's engineering shear strains (yz, zx, xy) at time t (the probe's)."""
        seg = self.current
        if self.finished_at is not None:
            t = min(t, self.finished_at)
        return seg.shear(t)

    def advance(self, t: float, axial_stress: float, mean_stress: float) -> None:
        """Called at every increment with the cell's stresses (MPa, compressive positive): end
        the segment when its condition is met, and start the next step or finish."""
        if self.finished_at is not None:
            return
        seg = self.current
        measure = mean_stress if seg.measure == "mean" else axial_stress
        ended = capped = False
        if seg.stop == "stress":
            ended = measure >= seg.target
        elif seg.stop == "unload":
            ended = measure <= seg.target
        if not ended and t >= seg.end_time():
            ended, capped = True, seg.stop in ("stress", "unload")
        if not ended:
            return
        seg.t_end = t
        seg.strain_end = seg.strain(t)
        if capped:
            what = "reached" if seg.stop == "stress" else "fell to zero"
            self.stopped_by = (f"step[{seg.index}] ({self.steps[seg.index].label()}): the stress never {what}; "
                               f"it stopped at {seg.cap} with {measure:.4g} MPa")
            self.finished_at = t
            return
        if seg.index + 1 < len(self.steps):
            self.start_step(seg.index + 1, t, seg.strain_end, axial_stress, mean_stress)
        else:
            self.finished_at = t

    def complete(self, t: float, tolerance: float = 1e-9) -> bool:
        """Whether the programme has run every step by time t (the last strain-controlled
        segment counts as done at its end time, up to ``tolerance`` of its duration)."""
        seg = self.current
        if self.finished_at is not None:
            return self.stopped_by is None
        return (seg.index == len(self.steps) - 1 and seg.stop in (None, "probe")
                and t >= seg.end_time() - tolerance * seg.duration)

    def peak_rate(self) -> np.ndarray:
        return np.max([s.peak_rate() for s in self.segments], axis=0)


class ProgrammeMotion:
    """Displacement of the upper wall on ``axis``: (L_i0 (exp E_i(t) - 1)) e_i, E from the
    programme. Quacks like ``contact.walls.WallMotion`` (displacement, peak_velocity)."""

    def __init__(self, axis: int, length0: float, programme: Programme):
        self.axis = int(axis)
        self.length0 = float(length0)
        self.programme = programme
        self._last = None  # (value, read-only array) of the last displacement

    def displacement(self, t: float) -> np.ndarray:
        """(3,) mm, read-only: the same array as the last call while the value stays the same
        (a wall whose strain does not change, e.g. the side walls of a closed die)."""
        value = self.length0 * math.expm1(float(self.programme.strain(t)[self.axis]))
        last = self._last
        if last is not None and last[0] == value and math.copysign(1.0, value) == math.copysign(1.0, last[0]):
            return last[1]
        d = np.zeros(3)
        d[self.axis] = value
        d.flags.writeable = False
        self._last = (value, d)
        return d

    def peak_velocity(self) -> np.ndarray:
        """Velocity bound (mm/s) of the segments planned so far: L0 |dE/dt|max (the cell only
        shrinks on loading; an unloading segment moves back at most to the initial box)."""
        v = np.zeros(3)
        v[self.axis] = self.length0 * float(self.programme.peak_rate()[self.axis])
        return v


class ProgrammeControl:
    """A solver term that runs the programme: after the walls' forces at each increment it reads
    their reactions and gives the programme the cell's stresses (filtered, see
    STRESS_FILTER_INCREMENTS), and at each history output records
    the step index and the density measures (solid fraction, overlap volume fraction, deepest
    wall penetration). It applies no force and bounds no increment."""

    name = "programme"

    def __init__(self, programme: Programme, walls: list, lengths0, solid_volume: float, contact=None,
                 stress_source=None, shear_source=None):
        """``stress_source``: ``f(t) -> (3,)`` per-axis Cauchy stress (MPa, compressive positive)
        of a cell without walls (the periodic cell's homogenised stress); None: the walls'.
        ``shear_source``: ``f(t) -> (3,)`` its shear stresses -(sigma_yz, sigma_zx, sigma_xy)
        (MPa) for the probe of a cell that shears; None: zeros."""
        self.stress_source = stress_source
        self.shear_source = shear_source
        self.programme = programme
        self.lengths0 = np.asarray(lengths0, dtype=np.float64)
        self.walls = walls  # x0, x1, y0, y1, z0, z1
        self.solid_volume = float(solid_volume)
        self.contact = contact
        self._model = self._state = None
        self._filtered = None  # (axial, mean) stress averaged over ~STRESS_FILTER_INCREMENTS
        self.overlap_note = None
        self._lengths_at = None  # (strain, edge lengths) of the last ``edge_lengths`` call

    def bind(self, model) -> None:
        self._model = model

    def stable_dt(self, model) -> float:
        return math.inf

    def stresses(self, t: float) -> tuple[float, float, np.ndarray]:
        """(axial, mean, per-axis) Cauchy stress of the cell (MPa, compressive positive) now."""
        if self.stress_source is not None:
            sigma = np.asarray(self.stress_source(t), dtype=np.float64)
            return float(sigma[self.programme.axial_axis]), float(sigma.mean()), sigma
        # in Python floats: the operations of the numpy expressions, in their order (the mean of
        # three is numpy's ((s0 + s1) + s2) / 3), without a numpy call per operation
        L = self.edge_lengths(t).tolist()
        s = [0.0, 0.0, 0.0]
        for i in range(3):
            lo, hi = self.walls[2 * i], self.walls[2 * i + 1]
            force = 0.5 * (float(_reaction(hi)[i]) - float(_reaction(lo)[i]))
            s[i] = force / (L[(i + 1) % 3] * L[(i + 2) % 3])
        return s[self.programme.axial_axis], (s[0] + s[1] + s[2]) / 3.0, np.array(s)

    def edge_lengths(self, t: float) -> np.ndarray:
        """(3,) the cell's edge lengths (mm) at time t, read-only (kept while the strain is)."""
        strain = self.programme.strain(t)
        at = self._lengths_at
        if at is None or at[0] is not strain:
            lengths = self.lengths0 * np.exp(strain)
            lengths.flags.writeable = False
            self._lengths_at = at = (strain, lengths)
        return at[1]

    def apply(self, model, state) -> None:
        self._state = state
        axial, mean, sigma = self.stresses(state.t)
        if self.programme.probing:  # the probe's stresses (observe takes them only then)
            shear = np.zeros(3) if self.shear_source is None else self.shear_source(state.t)
            self.programme.observe(state.t, np.concatenate([sigma, shear]))
        if self._filtered is None:
            self._filtered = (axial, mean)
        w = 1.0 / STRESS_FILTER_INCREMENTS
        fa, fm = self._filtered
        self._filtered = (fa + w * (axial - fa), fm + w * (mean - fm))
        self.programme.advance(state.t, *self._filtered)

    def energies(self) -> dict:
        return {}

    def checkpoint_state(self) -> dict:
        """The programme's progress (its segments so far, how it ended) and the stress filter."""
        prog = self.programme
        return {"filtered": None if self._filtered is None else list(self._filtered),
                "finished_at": prog.finished_at, "stopped_by": prog.stopped_by,
                "last_loading": None if prog.last_loading is None else prog.steps.index(prog.last_loading),
                "segments": [asdict(seg) for seg in prog.segments]}

    def restore_state(self, saved: dict) -> None:
        prog = self.programme
        self._filtered = None if saved["filtered"] is None else tuple(saved["filtered"])
        prog.finished_at, prog.stopped_by = saved["finished_at"], saved["stopped_by"]
        last = saved["last_loading"]
        prog.last_loading = None if last is None else prog.steps[last]
        prog.segments = [Segment(**{k: (np.asarray(v) if isinstance(v, list) and k != "probe" else v)
                                    for k, v in seg.items()})
                         for seg in saved["segments"]]

    def record(self) -> dict:
        state = self._state
        seg = self.programme.current
        out = {"step": seg.index, "solid_fraction": 0.0, "overlap_volume_fraction": 0.0,
               "wall_penetration_max": 0.0}
        if state is None:
            return out
        L = self.edge_lengths(state.t)
        out["solid_fraction"] = current_solid_volume(self._model, state) / float(np.prod(L))
        out["overlap_volume_fraction"] = self.overlap_volume(state) / self.solid_volume
        out["wall_penetration_max"] = max((_penetration(w) for w in self.walls), default=0.0)
        return out

    def overlap_volume(self, state) -> float:
        if self.contact is None:  # one particle: nothing to overlap
            return 0.0
        method = getattr(self.contact, "overlap_volume", None)
        if method is None:
            self.overlap_note = ("overlap_volume_fraction is 0: this build's ParticleContact has no "
                                 "overlap_volume method yet")
            return 0.0
        return float(method(self._model, state))

    def summary(self) -> dict:
        return {}


def current_solid_volume(model, state) -> float:
    """Sum of the current element volumes (mm^3): det[x1-x0, x2-x0, x3-x0] / 6 over the tets
    (a numba pass in numpy's operation order, ``solver._kernels.tet_volumes6``)."""
    from mpfem.solver._kernels import tet_volumes6

    volumes6 = np.empty(model.n_elements)
    tet_volumes6(model.geometry.tets, state.x, volumes6)
    return float(volumes6.sum() / 6.0)


def _reaction(wall) -> np.ndarray:
    """The wall's current reaction (N): what the material pushes on it (``reaction``, or the
    force of its history record)."""
    reaction = getattr(wall, "reaction", None)
    return reaction if reaction is not None else wall.record()["force"]


def _penetration(wall) -> float:
    """Deepest current penetration (mm) of a node into the wall, from its gaps."""
    current = getattr(wall, "current_penetration", None)
    if current is not None:
        return float(current())
    gap = getattr(wall, "gap", None)
    return float(max(0.0, -np.min(gap))) if gap is not None and gap.size else 0.0

