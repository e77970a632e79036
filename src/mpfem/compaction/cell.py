"""A numerical compaction test: a packing in six rigid frictionless walls, driven along a path.

Set-up (thesis ch. 6): the particles of a packing (meshes from the geometry pipeline), one J2
material (default the thesis's MPFEM particle, Table 6-2, with a tabulated hardening law),
inter-particle Coulomb friction (default mu = 0.2), frictionless walls on the six faces of the
packing's box. The lower walls stay put; the upper walls move so that the cell follows a
loading programme (``mpfem.compaction.programme``): one step along a path
(``mpfem.compaction.path``) to a target (a final axial strain, relative density or axial
stress), or several steps (load, unload, reload) in one continuous run.

Macroscopic measures come from the wall positions and reactions through ``mpfem.post``
(compressive stress and strain positive): per axis the force is the mean of the two walls'
normal reactions, the edge length the distance between them.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from mpfem.compaction.programme import DEFAULT_DENSITY_CAP, DEFAULT_TIME_PER_VOLUME_STRAIN  # noqa: F401
from mpfem.compaction.config import CELL_KINDS, material_of_label
from mpfem.compaction.die import DIE_PENALTY_SCALE, DIE_WALL_PENALTY_SCALE
from mpfem.contact.penalty import DEFAULT_MASTER_STIFFNESS, DEFAULT_NARROW_PHASE
from mpfem.contact.walls import MIRROR_WALL_SCALE_FACTOR
from mpfem.errors import InputError, InstabilityError

#: Thesis Table 6-2 particle (MCC granules): E (MPa), nu, density (t/mm^3), initial yield (MPa).
THESIS_PARTICLE = {"E": 1300.0, "nu": 0.35, "density": 1.48e-9}
#: Hardening law of the particle, (equivalent plastic strain, yield stress MPa). The thesis
#: (Fig. 6-1) chose its law by hand to match its die curve and does not tabulate it; this table
#: was identified by ``mpfem calibrate hardening --thesis --density-range 0.68,0.97`` (5 rows,
#: default packing and defaults, 2 workers) on the thesis's own MPFEM closed-die curve (Appendix,
#: 9 rows, relative density 0.686 -> 0.964), then re-identified as the physics moved: after the
#: walls became mirrors (8 runs, rms 0.46 %), on the issue-15 compaction defaults (selective
#: mass scaling, contact scale 1.25, walls 2.5: 9 runs, rms 0.47 %, max 0.76 %), and last
#: (2026-12-15, session 6) on contact scale 2.5, walls 5 and the "active" narrow phase, where
#: the previous table missed by rms 4.71 %, max 6.30 %: the same command with ``--config
#: warm.toml`` holding the previous table as [material] hardening (docs/logs/hard_2026-12-15/),
#: each run ending at the target's last density: 15 runs, 333 s wall, 278 CPU s on 2 shared
#: cores, rms misfit 0.43 %, max 0.67 %, status converged (docs/fit.md; log, JSON and the full
#: precision table in docs/logs/f25_2026-12-15/). Rounded here to 6 digits. Valid to eps_p ~
#: 0.53 (the 95 % quantile reached by 0.964), constant beyond. The first three rows are weakly
#: determined by that curve (in the third identification's Jacobian, 5 % on sigma_0, sigma_1 or
#: sigma_2 alone moved the rms misfit by 0.27, 0.02, 0.28 points, on sigma_3 by 1.40 and
#: sigma_4 by 0.66), so its 14.9 MPa initial yield is no measurement of the single-particle
#: yield (thesis ch. 3: 45 MPa). The die cell runs at its own contact scale (compaction.die.
#: DIE_PENALTY_SCALE 1.25), where the same table gives a softer curve (in the six-wall cell
#: f = 1.25 lies 2.4-4.5 % below f = 2.5 at rho 0.6-0.85, docs/performance.md "Accuracy check").
#: It replaces an invented table (``hardening.INITIAL_SHAPE``, rms misfit 20.9 % on the curve).
THESIS_PARTICLE_HARDENING = ((0.0, 14.9231), (0.0328795, 16.7247), (0.131518, 22.2492), (0.295915, 84.2143),
                             (0.526072, 174.856))
#: Default quasi-static control: mass scaling to this increment (s), with the loading time per
#: unit of |ln(V/V0)| DEFAULT_TIME_PER_VOLUME_STRAIN (compaction.programme). Chosen on the
#: default packing so that ALLKE/ALLIE stays below 5 % (see docs/compaction.md for the study).
#: Revisited once contact no longer cut the increment (issue 15, selective scaling, f = 1.25):
#: against the same springs at 5e-8 s (18 862 steps) Sigma_a at rho 0.6 / 0.7 / 0.8 / 0.85 is
#: +3.5 / +1.3 / -0.1 / -0.8 % at 2e-7 s (4 716 steps), +1.3 / -0.8 / -1.6 / -2.6 % at 1.5e-7 s,
#: -3.9 / -2.1 / -2.7 / -3.0 % at 1e-7 s: no target below 2e-7 s is within 2 % at every density,
#: and above it the loading time grows with the target (390 wave transits of the mass-scaled
#: cell, compaction.programme), so 4e-7 s costs the same steps (4 683) for the same curve (0.05 %).
DEFAULT_TARGET_DT = 2.0e-7
#: Penalty scale of particle contact in compaction (the walls': below), in the six-wall and
#: periodic cells (the die cell keeps 1.25: compaction.die.DIE_PENALTY_SCALE). Contact areas are
#: large and the pressures moderate (< 3 sigma_y), so a scale near 1 keeps penetrations below
#: ~2 % of the local element size (p h / (3 K)); with contact-aware selective mass scaling on
#: (below) the springs no longer cut the increment, and the scale sets the curve's accuracy at
#: no cost in steps. Chosen on the default job against the rigid, quasi-static curve Sigma_rq
#: (every run of the accuracy study extrapolated to 1/f -> 0 and 1/N^2 -> 0, ``python
#: benchmarks/bench_penalty.py --extrapolate``, docs/performance.md "Accuracy check"), first on
#: the second hardening table (f = 2.5 +3.2 / +2.0 / -0.8 / -1.7 % at rho 0.6 / 0.7 / 0.8 /
#: 0.85, f = 1.25 -4.4 / -5.9 % at rho 0.8 / 0.85), then rerun on the shipped table (session 7,
#: docs/logs/acc_2026-12-15_s7): f = 2.5 +1.7 / +2.1 / +0.0 / -0.7 %, f = 1.25 -0.9 / -1.3 / -3.1 /
#: -4.4 % (with a 1/N inertia term instead: +6.1 / +6.2 / +2.5 / +1.4 %; against its own 10 f
#: reference 5.2 %: the issue's 2 % check is not met as written; docs/performance.md "The 2 %
#: check on the shipped table"), at the same 4 716 steps (2e-7 s). At f = 2.5 penetration,
#: overlap and wall penetration are about half f = 1.25's (default job: 5.07 um, 0.168 %,
#: 1.86 um against 9.09 um, 0.338 %, 3.99 um), 2.85x the model's mass is added at the contacts
#: (1.37x), ALLKE/ALLIE is 2.06 % (1.34 %), the same 4 716 steps: docs/performance.md
#: "Compaction defaults f = 2.5 (session 7)". The hardening table above was identified at this scale.
COMPACTION_PENALTY_SCALE = 2.5
#: Contact-aware selective mass scaling (solver.contact_mass) on the walls and die cells: on
#: wherever the job is mass-scaled to a target increment (the default DEFAULT_TARGET_DT; off
#: with ``mass_scaling`` none or a factor, CompactionSpec), so that contact never cuts the
#: increment (the summary's ``increment_limited_by`` says "elements").
COMPACTION_CONTACT_MASS_SCALING = True
#: The periodic cell's default of the same option: off (explicit ``contact_mass_scaling = true``
#: works there). With it on, the issue-14 probe match fails at the shipped defaults: one elastic
#: sphere, sc, mesh 0.15, iso 8 %, probe 1e-3 (tests/compaction/test_moduli.py), the periodic
#: cell's bulk response is 1234 MPa with selective scaling and 1355 without, the wall cell's
#: 1388 either way (12.5 % against the 5 % claim; measured at contact scale 1.25). Session 9: a state
#: of the spinning frictionless sphere, not the scaling (the same discrete values with and without
#: it; with friction 0.2 the periodic probe reads 1408.3 MPa either way: docs/compaction.md). Kept off
#: until the slow match test is restated on a probe that cannot spin.
PERIODIC_CONTACT_MASS_SCALING = False
#: The cell's walls stand for the packing's mirror images (symmetry planes): their scale is the
#: one that gives a node the spring of contact at COMPACTION_PENALTY_SCALE against its mirror
#: image (mpfem.contact.walls.MIRROR_WALL_SCALE_FACTOR), so that one sphere in the walls and in
#: the periodic cell is the same discrete problem (docs/contact.md "Walls as mirrors").
COMPACTION_WALL_PENALTY_SCALE = MIRROR_WALL_SCALE_FACTOR * COMPACTION_PENALTY_SCALE
AXES = "xyz"
#: A warning when the particles' overlap volume exceeds this fraction of the solid volume: the
#: relative density (box volume based) is then too high by about that fraction.
OVERLAP_WARNING_FRACTION = 0.01


# CompactionSpec shares its field layout with scene.WallSpec and io.inp.DeckWall only in shape:
# each is its own layer's record (a workflow may not hand its spec to io, io may not import the scene).
@dataclass
class CompactionSpec:
    """Everything that defines a compaction run (JSON-serialisable, for resume and campaigns)."""

    packing: str | None = None  # folder or packing.json; None: the embedded default packing
    path: str = "closed-die"
    to_density: float | None = None
    to_strain: float | None = None  # axial Hencky strain, compressive positive
    to_stress: float | None = None  # axial Cauchy stress, MPa, compressive positive
    model: str = "j2"  # "j2" (with ``hardening``) or "elastic"
    E: float = THESIS_PARTICLE["E"]
    nu: float = THESIS_PARTICLE["nu"]
    density: float = THESIS_PARTICLE["density"]
    hardening: tuple = THESIS_PARTICLE_HARDENING
    beyond_table: str = "constant"  # J2 hardening past the last row: "constant" or "extrapolate"
    #: a mixture: {label: {model, E, nu, density, hardening, beyond_table}} for the particles the
    #: packing labels so (keys not given: the fields above); None: one material
    materials: dict | None = None
    friction: float = 0.2
    tau_max: float | None = None
    #: particle contact's and the walls' penalty scales; None: the cell's defaults
    #: (COMPACTION_PENALTY_SCALE, COMPACTION_WALL_PENALTY_SCALE; on the die cell
    #: compaction.die.DIE_PENALTY_SCALE, DIE_WALL_PENALTY_SCALE), set in __post_init__
    contact_penalty_scale: float | None = None
    wall_penalty_scale: float | None = None
    #: "geometric" (k = f K A^2 / V, f the scales above) or "mass" (k = s m / dt^2 with
    #: s = DEFAULT_MASS_PENALTY_SCALE times the scales above), particles and walls alike
    stiffness: str = "geometric"
    #: particle contact's master side: "nodal" or "facet" (contact.penalty, docs/contact.md)
    master_stiffness: str = DEFAULT_MASTER_STIFFNESS
    #: particle contact's narrow phase: "all" or "active" (contact.penalty, docs/performance.md)
    narrow_phase: str = DEFAULT_NARROW_PHASE
    #: mass added to the nodes in contact so that the springs keep the target increment
    #: (solver.contact_mass; walls, die and periodic cells); None: COMPACTION_CONTACT_MASS_SCALING
    #: (PERIODIC_CONTACT_MASS_SCALING on the periodic cell) where ``mass_scaling`` has a target
    #: increment, else off (__post_init__)
    contact_mass_scaling: bool | None = None
    element: str = "tet4-anp"
    mass_scaling: dict | None = field(default_factory=lambda: {"target_dt": DEFAULT_TARGET_DT})
    dt_safety: float = 0.9
    bulk_viscosity: tuple = (0.06, 1.2)  # linear, quadratic (Abaqus defaults)
    duration: float | None = None  # s; None: DEFAULT_TIME_PER_VOLUME_STRAIN * |ln(V/V0)|
    cell: str = "walls"  # "walls", "die" (compaction.die) or "periodic" (compaction.periodic)
    diameter: float | None = None  # die cell: die diameter, mm (None: the die packing's)
    wall_friction: float = 0.0  # die cell: Coulomb friction of the die wall (punches frictionless)
    steps: list | None = None  # loading programme: dicts of ProgrammeStep; None: one step (path, to_*)
    max_density: float = DEFAULT_DENSITY_CAP  # cap of a to_stress run (relative density)
    axial_axis: int = 2
    history_every: int = 50
    fields_every: int = 0
    checkpoint_every: int = 0
    threads: int | None = None

    def __post_init__(self):
        targets = [t for t in (self.to_density, self.to_strain, self.to_stress) if t is not None]
        if len(targets) > 1:
            raise InputError("target", "give one of to_density, to_strain, to_stress")
        if not targets and self.steps is None:
            self.to_density = 0.85
        if self.to_strain is not None and not 0 < self.to_strain < 3:
            raise InputError("--to-strain", f"axial strain {self.to_strain} must lie in (0, 3)")
        if self.to_stress is not None and not self.to_stress > 0:
            raise InputError("--to-stress", "the target axial stress must be positive (MPa)")
        if self.cell not in CELL_KINDS:
            raise InputError("cell.kind", f"unknown cell {self.cell!r}", f"use one of {CELL_KINDS}")
        if self.contact_penalty_scale is None:
            self.contact_penalty_scale = DIE_PENALTY_SCALE if self.cell == "die" else COMPACTION_PENALTY_SCALE
        if self.wall_penalty_scale is None:
            self.wall_penalty_scale = DIE_WALL_PENALTY_SCALE if self.cell == "die" else COMPACTION_WALL_PENALTY_SCALE
        if self.contact_mass_scaling is None:
            # selective scaling sizes the contact nodes for the mass-scaling target; without one
            # (mass_scaling none or a factor) the user asked for the model's own inertia, and at
            # stiff walls the added mass would be large (the elastic cube of
            # tests/compaction/test_compaction.py, walls at scale 100, no mass scaling: T_a 21 %
            # below the continuum's with it, within 1 % without)
            on = PERIODIC_CONTACT_MASS_SCALING if self.cell == "periodic" else COMPACTION_CONTACT_MASS_SCALING
            self.contact_mass_scaling = on and bool((self.mass_scaling or {}).get("target_dt"))
        if self.steps is not None:
            if targets:
                raise InputError("target", "a loading programme ([[step]]) carries its own targets",
                                 "drop to_density/to_strain/to_stress or the steps")
            if not self.steps:
                raise InputError("step", "the loading programme has no step")
        self.programme_steps()  # validates the steps
        if self.axial_axis not in (0, 1, 2):
            raise InputError("axial_axis", "must be 0, 1 or 2")
        if not self.friction >= 0:
            raise InputError("--friction", "must be >= 0")
        if not self.wall_friction >= 0:
            raise InputError("cell.wall_friction", f"must be >= 0, got {self.wall_friction}")
        if self.diameter is not None and not self.diameter > 0:
            raise InputError("cell.diameter", f"must be positive (mm), got {self.diameter}")
        if self.cell == "periodic" and self.stiffness != "geometric":
            raise InputError("contact.stiffness", f"{self.stiffness!r} springs are not available on the periodic "
                             "cell (its ghost images carry no mass)", 'use "geometric" (the default) there')
        self.hardening = tuple(tuple(float(c) for c in row) for row in self.hardening)
        for m in (self.materials or {}).values():  # JSON gives lists back; keep rows as tuples
            if "hardening" in m:
                m["hardening"] = tuple(tuple(float(c) for c in row) for row in m["hardening"])

    def programme_steps(self) -> list:
        """The loading programme as ``ProgrammeStep`` objects (one step for a plain run)."""
        from mpfem.compaction.programme import ProgrammeStep

        if self.steps is None:
            one = ProgrammeStep(path=self.path, to_density=self.to_density, to_strain=self.to_strain,
                                to_stress=self.to_stress, duration=self.duration, max_density=self.max_density)
            return [one.check(None)]
        if self.duration is not None:
            raise InputError("duration", "a loading programme takes its durations per step",
                             "set duration in each [[step]] instead")
        steps, path = [], "closed-die"  # a loading step without a path keeps the previous one's
        for i, d in enumerate(self.steps):
            d = dict(d)
            if not d.get("unload"):
                path = d.setdefault("path", path)
            steps.append(ProgrammeStep(**d).check(f"step[{i}]"))
        if steps[0].unload:
            raise InputError("step[0].unload", "the programme starts unloaded: there is nothing to unload",
                             "start with a loading step")
        return steps

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1)

    @classmethod
    def from_json(cls, text: str) -> "CompactionSpec":
        d = json.loads(text)
        for key in ("hardening", "bulk_viscosity"):
            if key in d:
                d[key] = tuple(tuple(r) if isinstance(r, list) else r for r in d[key])
        return cls(**d)


class CompactionTest:
    """Build and run one compaction test from a ``CompactionSpec``."""

    def __init__(self, spec: CompactionSpec, out_dir: str | Path | None = None, progress=None, packing=None):
        """``packing``: a ``mpfem.mesh.packing_io.Packing`` to use instead of ``spec.packing``."""
        from mpfem.compaction.path import LoadingPath
        from mpfem.mesh.packing_io import default_packing_path, default_periodic_packing_path, read_packing

        self.spec = spec
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.progress = progress
        self.steps = spec.programme_steps()
        first = self.steps[0]  # a loading step (programme_steps checks it)
        self.path = _loading_path(first.path, spec.axial_axis)
        default = default_periodic_packing_path() if spec.cell == "periodic" else default_packing_path()
        self.packing = packing if packing is not None else read_packing(spec.packing or default)
        self.box_min = np.asarray(self.packing.box_min, dtype=np.float64)
        self.box_max = np.asarray(self.packing.box_max, dtype=np.float64)
        self.lengths0 = self.box_max - self.box_min
        self.die = None
        if spec.cell == "die":  # the die's area and the fill height (compaction.die)
            from mpfem.compaction.die import DieGeometry, check_die_programme

            check_die_programme(self.steps)
            self.die = DieGeometry(self.packing, spec.diameter, spec.axial_axis)
            self.lengths0 = self.die.lengths0()
        self.particle_materials = [material_of_label(spec, p.material) for p in self.packing.particles]
        self.solid_volume = float(self.packing.solid_volume)
        self.rd0 = self.solid_volume / float(np.prod(self.lengths0))
        self.programme = self._new_programme()
        self.duration = self.programme.estimated_duration()

    def _new_programme(self):
        from mpfem.compaction.programme import Programme

        return Programme(self.steps, self.rd0, self.spec.E, self.spec.axial_axis, plain=self.spec.steps is None,
                         time_per_volume_strain=self.time_per_volume_strain(),
                         probe_inertia_factor=self.probe_inertia_factor())

    def expected_contact_mass(self) -> float:
        """a, the mass (over the mass-scaled model's) the contacts are expected to add during the
        run: CONTACT_MASS_PER_PENALTY_SCALE x the contact penalty scale with selective mass
        scaling on and geometric springs (2.75 at the shipped 2.5), 0 otherwise. A wave crosses
        the cell sqrt(1 + a) times slower (the probe's stages, the counted-transit rule)."""
        from mpfem.compaction.programme import CONTACT_MASS_PER_PENALTY_SCALE

        s = self.spec
        if not s.contact_mass_scaling or s.stiffness != "geometric":
            return 0.0
        return CONTACT_MASS_PER_PENALTY_SCALE * s.contact_penalty_scale

    def probe_inertia_factor(self) -> float:
        """How much longer the moduli probe's stages are than the plain transits
        (Programme.probe_times): sqrt(1 + a), a = ``expected_contact_mass`` (1 without selective
        scaling: the periodic cell's default probe keeps its bits)."""
        return math.sqrt(1.0 + self.expected_contact_mass())

    def time_per_volume_strain(self, count_contact_mass: bool | None = None) -> float:
        """Default loading time per unit strain (s): DEFAULT_TIME_PER_VOLUME_STRAIN, or
        TRANSITS_PER_VOLUME_STRAIN wave transits of the (mass-scaled) cell if longer (a larger
        cell); with ``count_contact_mass`` (default COUNT_CONTACT_MASS_IN_TRANSIT) and selective
        mass scaling on, the transit is sqrt(1 + a) times longer, a = ``expected_contact_mass``;
        ``loading_time_rule`` says which and why."""
        from mpfem.compaction.programme import (
            CONTACT_MASS_PER_PENALTY_SCALE, COUNT_CONTACT_MASS_IN_TRANSIT, TRANSITS_PER_VOLUME_STRAIN,
            cell_transit_time)
        s = self.spec
        if count_contact_mass is None:
            count_contact_mass = COUNT_CONTACT_MASS_IN_TRANSIT
        edges = [np.linalg.norm(p.mesh.points[p.mesh.tets[:, 1]] - p.mesh.points[p.mesh.tets[:, 0]], axis=1)
                 for p in self.packing.particles]
        edge = float(np.median(np.concatenate(edges))) if edges else 0.0
        target = (s.mass_scaling or {}).get("target_dt")
        transit = cell_transit_time(self.lengths0, edge, s.E, s.nu, s.density, target, s.dt_safety)
        # the elements' mass scaling is in the transit; the mass selective scaling adds at the
        # contacts during the run (summary: contact_added_mass_max) only if counted
        if not s.contact_mass_scaling:
            mass = ""
        elif count_contact_mass and s.stiffness == "geometric":
            added = self.expected_contact_mass()
            transit *= math.sqrt(1.0 + added)
            mass = (f"; counting the {added:.3g}x the model's mass the contacts are expected to add "
                    f"(CONTACT_MASS_PER_PENALTY_SCALE {CONTACT_MASS_PER_PENALTY_SCALE:g} x contact scale "
                    f"{s.contact_penalty_scale:g})")
        else:
            mass = "; the mass added at the contacts is not counted"
        by_transits = TRANSITS_PER_VOLUME_STRAIN * transit
        if by_transits > DEFAULT_TIME_PER_VOLUME_STRAIN:
            self.loading_time_rule = (f"{by_transits:.3g} s per unit strain: {TRANSITS_PER_VOLUME_STRAIN:g} wave "
                                      f"transits of the mass-scaled cell ({transit:.3g} s each{mass}), longer "
                                      f"than the default {DEFAULT_TIME_PER_VOLUME_STRAIN:g} s, so that the kinetic "
                                      "energy of the loading, ALLKE/ALLIE, stays as small as on the default packing")
            return by_transits
        self.loading_time_rule = (f"{DEFAULT_TIME_PER_VOLUME_STRAIN:g} s per unit strain (the default; "
                                  f"{TRANSITS_PER_VOLUME_STRAIN:g} wave transits of this cell, {transit:.3g} s "
                                  f"each{mass}, are shorter)")
        return DEFAULT_TIME_PER_VOLUME_STRAIN

    # -- building -------------------------------------------------------------------------------
    def scene_dict(self) -> dict:
        s = self.spec
        names = [p.material or "particle" for p in self.packing.particles]  # one scene material per label
        materials = dict(zip(names, self.particle_materials))
        parts = [{"name": f"particle_{p.id:03d}", "material": name, "mesh": p.mesh}
                 for p, name in zip(self.packing.particles, names)]
        contact = {"friction": s.friction}
        if s.tau_max is not None:
            contact["tau_max"] = s.tau_max
        contact["penalty_scale"] = s.contact_penalty_scale * self._mass_scale_factor()
        contact["stiffness"] = s.stiffness
        contact["master_stiffness"] = s.master_stiffness
        contact["narrow_phase"] = s.narrow_phase
        solver = {"duration": self.duration, "element": s.element, "dt_safety": s.dt_safety,
                  "bulk_viscosity": list(s.bulk_viscosity)}
        if s.mass_scaling:
            solver["mass_scaling"] = dict(s.mass_scaling)
        if s.threads:
            solver["threads"] = s.threads
        return {"material": materials, "part": parts, "contact": contact, "solver": solver,
                "output": {"history_every": s.history_every, "fields_every": s.fields_every}}

    def walls(self) -> list:
        if self.spec.cell == "periodic":
            return []  # the periodic cell has none (compaction.periodic)
        from mpfem.compaction.programme import ProgrammeMotion
        from mpfem.contact.walls import NodeMotion, RigidWall

        s = self.spec
        if self.die is not None:
            from mpfem.compaction.die import die_walls

            return die_walls(self)
        scale = s.wall_penalty_scale * self._mass_scale_factor()
        walls = []
        near = NodeMotion()  # the six walls see the same nodes: each loops over those near it
        for i in range(3):
            e = np.zeros(3)
            e[i] = 1.0
            walls.append(RigidWall(f"{AXES[i]}0", self.box_min, e, penalty_scale=scale, stiffness=s.stiffness,
                                   node_motion=near))
            upper = self.box_min + self.lengths0 * e
            motion = ProgrammeMotion(i, self.lengths0[i], self.programme)
            walls.append(RigidWall(f"{AXES[i]}1", upper, -e, motion, penalty_scale=scale, stiffness=s.stiffness,
                                   node_motion=near))
        return walls

    def _mass_scale_factor(self) -> float:
        """With mass-based springs the penalty scales are multiples of DEFAULT_MASS_PENALTY_SCALE
        (s = 0.1 x scale), else the geometric f itself."""
        from mpfem.contact.penalty import DEFAULT_MASS_PENALTY_SCALE

        return DEFAULT_MASS_PENALTY_SCALE if self.spec.stiffness == "mass" else 1.0

    def simulation(self):
        from mpfem.compaction.programme import ProgrammeControl
        from mpfem.scene import Scene
        from mpfem.solver.simulation import Simulation

        scene = Scene.from_dict(self.scene_dict())
        model = scene.build_model()
        walls = self.walls()
        others = scene.build_terms()
        contact = next((t for t in others if t.name == "contact"), None)
        if self.spec.cell == "periodic":
            return self._periodic_simulation(model, scene, others)
        if self.die is not None:
            from mpfem.compaction.die import DieControl

            control = DieControl(self.programme, walls, self.die, self.solid_volume, contact)
        else:
            control = ProgrammeControl(self.programme, walls, self.lengths0, self.solid_volume, contact)
        s = self.spec
        return Simulation(model, walls + [control] + others + self._probe_terms(), duration=self.duration,
                          dt_safety=scene.solver.dt_safety, history_every=s.history_every,
                          fields_every=s.fields_every, out_dir=self.out_dir, threads=s.threads,
                          progress=self._progress, stop=self._programme_done,
                          checkpoint_every=s.checkpoint_every, name="compact",
                          spec={"builder": "compaction", "compaction": asdict(s)},
                          contact_mass_scaling=s.contact_mass_scaling)

    def _periodic_simulation(self, model, scene, others):
        """The periodic cell (compaction.periodic): ghost-image contact, the homogenised stress
        for the programme, no walls."""
        from mpfem.compaction.periodic import PeriodicCell
        from mpfem.compaction.programme import ProgrammeControl
        from mpfem.contact.penalty import ParticleContact
        from mpfem.contact.periodic import PeriodicContact
        from mpfem.solver.simulation import Simulation

        s = self.spec
        cell = PeriodicCell(self.programme, self.lengths0, s.axial_axis)
        options = {"friction": s.friction, "tau_max": s.tau_max, "master_stiffness": s.master_stiffness,
                   "narrow_phase": s.narrow_phase, "penalty_scale": s.contact_penalty_scale}
        contact = PeriodicContact(ParticleContact(**options), cell.geometry)
        others = [t for t in others if t.name != "contact"]
        control = ProgrammeControl(self.programme, [], self.lengths0, self.solid_volume, contact,
                                   stress_source=cell.stresses, shear_source=cell.shear_stresses)
        self.programme.probe_shear = True  # the cell shears: the moduli probe runs its shear stages
        self.cell = cell
        return Simulation(model, [contact, cell, control] + others + self._probe_terms(), duration=self.duration,
                          dt_safety=scene.solver.dt_safety, history_every=s.history_every,
                          fields_every=s.fields_every, out_dir=self.out_dir, threads=s.threads,
                          progress=self._progress, stop=self._programme_done,
                          checkpoint_every=s.checkpoint_every, name="compact",
                          spec={"builder": "compaction", "compaction": asdict(s)},
                          contact_mass_scaling=s.contact_mass_scaling)

    def _probe_terms(self) -> list:
        """The damping of the moduli probe's holds (compaction.moduli), when a step probes."""
        if not any(step.probe for step in self.steps):
            return []
        from mpfem.compaction.moduli import ProbeDamping

        return [ProbeDamping(self.programme)]

    def edge_lengths(self, state) -> np.ndarray:
        """Current edge lengths of the cell (mm), from the wall positions at state.t."""
        if self.die is not None:  # the die's equivalent square and the punches' distance
            return self._control.edge_lengths(state.t)
        if self.spec.cell == "periodic":
            return self.cell.lengths(state.t)
        return np.array([hi.position(state.t)[i] - lo.position(state.t)[i]
                         for i, (lo, hi) in enumerate(self._walls_on_axis(j) for j in range(3))])

    def _axial_stress(self, state) -> float:
        return self._control.stresses(state.t)[0]

    def _walls_on_axis(self, i):
        return self._terms[2 * i], self._terms[2 * i + 1]

    def _programme_done(self, state, energies) -> bool:
        return self._control.programme.finished_at is not None

    def _progress(self, state, energies):
        if getattr(self, "recorder", None) is not None:
            self.recorder.record(state)  # per-particle history rows and snapshots (issue 17)
        if getattr(self, "kinetic", None) is not None:
            self.kinetic.record(state)  # the affine / fluctuation kinetic energies (compaction.quasi_static)
        if self.progress is not None:
            self.progress(self, state, energies)

    # -- running --------------------------------------------------------------------------------
    def run(self, resume: bool = False) -> "CompactionResult":
        from mpfem.compaction.particles import ParticleRecorder

        if resume and self.out_dir is None:
            raise InputError("--resume", "needs the run's output folder")
        sim = self.simulation()
        self.recorder = ParticleRecorder(self, sim.model, sim.terms)
        sim.observers.append(self.recorder)  # its rows travel in the checkpoint
        self.kinetic = None
        if self.spec.cell == "walls":  # the six walls lead the terms (simulation)
            from mpfem.compaction.quasi_static import AffineKinetic

            self.kinetic = AffineKinetic(sim.model, sim.terms[:6])
            sim.observers.append(self.kinetic)
        if resume:
            sim.restore(self.out_dir)
        elif self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            (self.out_dir / "compaction.json").write_text(self.spec.to_json())
        self._terms = sim.terms
        self._control = next(t for t in sim.terms if t.name == "programme")
        self.programme = self._control.programme
        try:
            result = sim.run()
        except InstabilityError as exc:
            raise self._inverted(exc) from None
        self.recorder.finish(result.state)
        return CompactionResult.from_run(self, result)

    def _inverted(self, exc: InstabilityError) -> InstabilityError:
        """The solver's error with the cell's state: which step, at which relative density, and
        what the user can do; summary.json (status "unstable") next to the history kept."""
        prog = self.programme
        rd = prog.density(prog.strain(exc.time))
        step = prog.current.index
        cause = (f"{exc.cause}; the cell was at relative density {rd:.4f} in step[{step}] "
                 f"({self.steps[step].label()}). Use a finer particle mesh, slower loading (a longer duration), "
                 "or stop below this density (to_density / max_density); mpfem does not remesh during a run")
        if self.out_dir is not None:
            summary = {"status": "unstable", "stopped_by": "inverted element", "relative_density_final": rd,
                       "error": f"{exc.where}: {cause}", "warnings": [f"stopped by an inverted element: {exc.where}"]}
            self.out_dir.mkdir(parents=True, exist_ok=True)
            (self.out_dir / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
        message = str(exc).split(" at step ")[0]
        return InstabilityError(message, step=exc.step, time=exc.time, where=exc.where, cause=cause,
                                output=exc.output)


@dataclass
class CompactionResult:
    """A finished compaction test: the solver result, the macroscopic measures and the summary."""

    spec: CompactionSpec
    path_name: str
    result: object
    macro: dict
    summary: dict

    @classmethod
    def from_run(cls, test: CompactionTest, result) -> "CompactionResult":
        from mpfem.post import box_measures

        h = result.history
        if test.die is not None:
            from mpfem.compaction.die import die_macro_inputs

            lengths, forces = die_macro_inputs(h, test)
        elif test.spec.cell == "periodic":
            from mpfem.compaction.periodic import macro_inputs as periodic_inputs

            lengths, forces = periodic_inputs(h["terms"]["cell"])
        else:
            lengths, forces = macro_inputs(h["walls"])
        macro = box_measures(lengths, forces, test.solid_volume, axial_axis=test.spec.axial_axis,
                             initial_lengths=test.lengths0)
        control = h.get("terms", {}).get("programme", {})
        for key in DENSITY_MEASURES:
            macro[key] = np.asarray(control.get(key, np.zeros(macro["E_a"].size)), dtype=np.float64)
        if test.die is not None:  # punch forces (N), sensors (MPa), height (mm) in /history/macro
            from mpfem.compaction.die import DIE_MEASURES

            for key in DIE_MEASURES + ("height",):
                macro[key] = np.asarray(control[key], dtype=np.float64)
        summary = dict(result.summary)
        summary.update({
            "path": test.path.name, "strain_ratio": test.path.strain_ratio,
            "particles": len(test.packing.particles),
            "relative_density_initial": test.rd0,
            "relative_density_final": float(macro["relative_density"][-1]),
            "axial_strain_final": float(macro["E_a"][-1]),
            "axial_stress_final": float(macro["Sigma_a"][-1]),
            "achieved_strain_ratio": _achieved_ratio(macro),
            "loading_time_rule": getattr(test, "loading_time_rule", None),
        })
        kinetic = getattr(test, "kinetic", None)
        summary.update(kinetic.summary(h) if kinetic is not None else
                       {"max_affine_ke_ie_ratio": None, "max_fluctuation_ke_ie_ratio": None})
        summary.update(density_summary(macro, test, summary["warnings"]))
        summary.update(programme_summary(test, result.state.t, macro, summary))
        if test.die is not None:
            from mpfem.compaction.die import die_summary

            summary.update(die_summary(macro, test, summary["warnings"]))
        summary["curve"] = curve_rows(macro)
        recorder = getattr(test, "recorder", None)
        if recorder is not None:  # per-particle results (issue 17): mean_coordination_final, ...
            summary.update(recorder.summary())
        out = cls(spec=test.spec, path_name=test.path.name, result=result, macro=macro, summary=summary)
        if test.out_dir is not None:
            out.write(test.out_dir)
            if recorder is not None:
                out.result.files.update(recorder.write(test.out_dir, out.result.files["history"], macro))
        return out

    def write(self, folder: Path) -> dict:
        """compact.h5 (solver history + /history/macro), curve.csv, summary.json, plots."""
        from mpfem.io.history import write_history

        folder.mkdir(parents=True, exist_ok=True)
        history = dict(self.result.history)
        history["macro"] = {k: v for k, v in self.macro.items()}
        # the curves are in /history/macro: the attributes keep the scalars (HDF5 limits their size)
        attrs = {k: v for k, v in self.summary.items() if k != "curve"}
        attrs["programme"] = [{k: v for k, v in d.items() if k != "unloading_curve"} for d in attrs["programme"]]
        h5 = write_history(folder / "compact.h5", history, attrs)
        csv = folder / "curve.csv"
        rows = self.summary["curve"]
        cols = list(rows[0]) if rows else []
        with open(csv, "w") as f:
            f.write(",".join(cols) + "\n")
            for r in rows:
                f.write(",".join(f"{r[c]:.6g}" for c in cols) + "\n")
        (folder / "summary.json").write_text(json.dumps(self.summary, indent=1, default=float))
        files = {"history": h5, "curve": csv, "summary": folder / "summary.json"}
        files.update(plot_curves(self.macro, folder, self.path_name))
        self.result.files.update(files)
        return files


CURVE_COLUMNS = ("E_a", "relative_density", "Sigma_a", "Sigma_r", "T_a", "T_r")
#: Density measures of the programme's control term, one value per history row (see
#: ``density_summary``): solid fraction, overlap volume / solid volume, deepest wall penetration (mm).
DENSITY_MEASURES = ("step", "solid_fraction", "overlap_volume_fraction", "wall_penetration_max")


def density_summary(macro: dict, test: CompactionTest, warnings: list) -> dict:
    """solid_fraction (deformed particle volume over box volume, final), overlap_volume_fraction
    (final, and its maximum over the run), wall_penetration_max (mm, over the run); a warning
    when the overlap exceeds OVERLAP_WARNING_FRACTION."""
    ovf = macro["overlap_volume_fraction"]
    out = {"solid_fraction": float(macro["solid_fraction"][-1]),
           "overlap_volume_fraction": float(ovf[-1]),
           "overlap_volume_fraction_max": float(ovf.max()),
           "wall_penetration_max": float(macro["wall_penetration_max"].max())}
    note = getattr(test, "_control", None) and test._control.overlap_note
    if note:
        warnings.append(note)
    if out["overlap_volume_fraction_max"] > OVERLAP_WARNING_FRACTION:
        i = int(np.argmax(ovf))
        warnings.append(f"the particles overlap by {ovf[i]:.2%} of the solid volume at relative density "
                        f"{macro['relative_density'][i]:.3f} (> {OVERLAP_WARNING_FRACTION:.0%}): the relative "
                        "density is too high by about as much; raise the contact penalty_scale or mesh finer")
    return out


def programme_summary(test: CompactionTest, t_end: float, macro: dict, summary: dict) -> dict:
    """``programme`` (one dict per step), the top-level ``springback_strain`` and
    ``unloading_modulus`` of the last unloading step, ``stopped_by`` and ``status``."""
    from mpfem.compaction.programme import UNLOADING_FIT_BAND

    prog = test.programme
    a = test.spec.axial_axis
    rows_step = macro["step"].astype(int)
    steps, out = [], {"springback_strain": None, "unloading_modulus": None}
    for seg in prog.segments:
        step = test.steps[seg.index]
        rows = np.flatnonzero(rows_step == seg.index)
        strain_end = seg.strain_end if seg.strain_end is not None else seg.strain(t_end)
        kind = "probe" if step.probe else "unload" if step.unload else "load"
        d = {"step": seg.index, "kind": kind, "label": step.label(),
             "t_start": seg.t_start, "t_end": seg.t_end if seg.t_end is not None else t_end,
             "relative_density_start": prog.density(seg.strain_start), "relative_density_end": prog.density(strain_end),
             "axial_strain_start": -float(seg.strain_start[a]), "axial_strain_end": -float(strain_end[a]),
             "stress_start": seg.stress_start,
             "rows": [int(rows[0]), int(rows[-1])] if rows.size else None}
        if rows.size:
            d["axial_stress_end"] = float(macro["Sigma_a"][rows[-1]])
        if step.unload:
            d.update(unloading(macro, rows, seg, strain_end, UNLOADING_FIT_BAND, a, summary["warnings"]))
            out["springback_strain"] = d["springback_strain"]
            out["unloading_modulus"] = d["unloading_modulus"]
        if step.probe and seg.t_end is not None:  # the tangent moduli (compaction.moduli)
            from mpfem.compaction.moduli import moduli

            d["moduli"] = out["moduli"] = moduli(seg, summary["warnings"])
        steps.append(d)
    out["programme"] = steps
    finished = prog.finished_at is not None or prog.complete(t_end)
    if prog.stopped_by:
        out["status"], out["stopped_by"] = "stopped", prog.stopped_by
    elif not finished:
        out["status"] = "stopped"
        i = prog.current.index
        out["stopped_by"] = (f"duration: the run's time limit {test.duration:.4g} s ended in step[{i}] "
                             f"({test.steps[i].label()})")
    else:
        out["stopped_by"] = "programme completed"
    if out.get("status") == "stopped":
        summary["warnings"].append(f"stopped before the end of the programme: {out['stopped_by']}")
    return out


def unloading(macro: dict, rows: np.ndarray, seg, end, band, axial_axis: int, warnings: list) -> dict:
    """Springback strain (compressive positive, axial; volumetric after an isostatic step), the
    unloading modulus (MPa: least-squares slope of stress over strain on the rows whose stress
    lies in ``band`` of the stress at the start of unloading) and the unloading curve; ``end``:
    the wall strains where the step ended."""
    iso = seg.measure == "mean"
    if iso:
        strain, stress = macro["E_a"] + 2 * macro["E_r"], (macro["Sigma_a"] + 2 * macro["Sigma_r"]) / 3.0
    else:
        strain, stress = macro["E_a"], macro["Sigma_a"]
    first = max(int(rows[0]) - 1, 0) if rows.size else 0  # the last row of the loading step
    sel = np.arange(first, int(rows[-1]) + 1) if rows.size else np.array([], dtype=int)
    start_strain = -float(np.sum(seg.strain_start)) if iso else -float(seg.strain_start[axial_axis])
    end_strain = -float(np.sum(end)) if iso else -float(end[axial_axis])
    lo, hi = band[0] * seg.stress_start, band[1] * seg.stress_start
    fit = sel[(stress[sel] >= lo) & (stress[sel] <= hi)]
    modulus = None
    if fit.size >= 3:
        modulus = float(np.polyfit(strain[fit], stress[fit], 1)[0])
    else:
        warnings.append(f"step[{seg.index}]: only {fit.size} history rows between {band[0]:.0%} and {band[1]:.0%} of "
                        "the unloading stress: no unloading modulus (lower history_every or unload more slowly)")
    return {"measure": "mean stress / volume strain" if iso else "axial stress / axial strain",
            "springback_strain": start_strain - end_strain, "unloading_modulus": modulus,
            "residual_stress": float(stress[sel[-1]]) if sel.size else None, "fit_rows": int(fit.size),
            "unloading_curve": [[float(strain[i]), float(stress[i])] for i in sel]}


def _loading_path(path, axial_axis: int):
    """A ``LoadingPath`` for the summary: the thesis path, or a named ratio for a rate vector
    (SR = mean lateral rate over the axial rate)."""
    from mpfem.compaction.path import LoadingPath
    from mpfem.compaction.programme import path_name, rates

    if not isinstance(path, (list, tuple)):
        return LoadingPath.parse(path)
    r = rates(path, "path", axial_axis)
    lateral = np.delete(r, axial_axis).mean()
    return LoadingPath(path_name(path), float(lateral / r[axial_axis]) if r[axial_axis] else math.nan)


def curve_rows(macro: dict) -> list[dict]:
    """Rows of the macroscopic curve: axial strain, relative density, axial and lateral Cauchy
    and Kirchhoff stresses (MPa, compressive positive)."""
    names = {"E_a": "axial_strain", "relative_density": "relative_density", "Sigma_a": "axial_cauchy",
             "Sigma_r": "lateral_cauchy", "T_a": "axial_kirchhoff", "T_r": "lateral_kirchhoff"}
    n = macro["E_a"].size
    return [{names[c]: float(macro[c][i]) for c in CURVE_COLUMNS} for i in range(n)]


def macro_inputs(walls: dict) -> tuple[np.ndarray, np.ndarray]:
    """Edge lengths (n, 3) from the six walls' positions and the compressive normal force per
    axis (n, 3): the mean of the two walls' normal reactions."""
    n = walls["x0"]["position"].shape[0]
    lengths = np.zeros((n, 3))
    forces = np.zeros((n, 3))
    for i, ax in enumerate(AXES):
        lo, hi = walls[f"{ax}0"], walls[f"{ax}1"]
        lengths[:, i] = hi["position"][:, i] - lo["position"][:, i]
        forces[:, i] = 0.5 * (hi["force"][:, i] - lo["force"][:, i])
    return lengths, forces


def _achieved_ratio(macro: dict) -> float | None:
    Ea, Er = macro["E_a"], macro["E_r"]
    ok = np.abs(Ea) > 1e-6
    return float(Er[ok][-1] / Ea[ok][-1]) if np.any(ok) else None


def plot_curves(macro: dict, folder: Path, title: str) -> dict:
    """stress_density.png (axial and lateral Cauchy stress against relative density) and
    kirchhoff_path.png (the path in (T_h, T_e) space)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = {}
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(macro["relative_density"], macro["Sigma_a"], label="axial")
    ax.plot(macro["relative_density"], macro["Sigma_r"], label="lateral")
    ax.set_xlabel("relative density")
    ax.set_ylabel("Cauchy stress (MPa, compressive +)")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    files["plot_stress_density"] = folder / "stress_density.png"
    fig.savefig(files["plot_stress_density"], dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(macro["T_h"], macro["T_e"])
    ax.set_xlabel("hydrostatic Kirchhoff stress T_h (MPa)")
    ax.set_ylabel("effective Kirchhoff stress T_e (MPa)")
    ax.set_title(title)
    fig.tight_layout()
    files["plot_kirchhoff_path"] = folder / "kirchhoff_path.png"
    fig.savefig(files["plot_kirchhoff_path"], dpi=110)
    plt.close(fig)
    return files
