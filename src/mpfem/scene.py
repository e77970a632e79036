"""Declarative scenes: TOML files or dicts -> validated dataclasses -> a ready Simulation.

Every key, its unit and its default is listed in ``docs/scene.md``. Unknown keys, wrong types and
impossible values raise ``InputError`` naming the key and the fix. Relative paths resolve against
the scene file's folder.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from mpfem.errors import InputError
from mpfem.material.base import MATERIALS, J2, Elastic

GEOMETRY_KEYS = ("sphere", "box", "stl", "mesh")

_MATERIAL_KEYS = {"model", "E", "nu", "density", "hardening", "beyond_table"}
_PART_KEYS = {"name", "material", "mesh_size", "velocity", "element", "mass_scaling", *GEOMETRY_KEYS}
_WALL_KEYS = {"name", "point", "normal", "displacement", "velocity", "friction", "penalty_scale", "parts", "tau_max", "stiffness"}
_CYLINDER_KEYS = {"name", "point", "axis", "radius", "side", "friction", "tau_max", "penalty_scale", "parts"}
_SOLVER_KEYS = {"duration", "element", "dt_safety", "bulk_viscosity", "mass_scaling", "dt", "threads",
                "initial_overlap", "renumber", "contact_mass_scaling"}
#: solver.initial_overlap: refuse overlapping particles, warn and let the penalty push them
#: apart gently (first half of the run), or shrink the overlapping parts (at most MAX_SHRINK).
INITIAL_OVERLAP = ("error", "warn", "shrink")
#: Shrinking for initial overlaps: each round scales the parts by 1 - SHRINK_MARGIN * depth / R,
#: R the smallest equivalent radius, at most SHRINK_ROUNDS rounds.
SHRINK_MARGIN = 1.5
SHRINK_ROUNDS = 20
#: "shrink" refuses to scale a part by more than this fraction: beyond it the change of the
#: packing (its density, its contacts) is no longer small against what the run measures.
MAX_SHRINK = 0.01
_OUTPUT_KEYS = {"dir", "history_every", "fields_every"}
_CONTACT_KEYS = {"friction", "penalty_scale", "tau_max", "skin", "pairs", "stiffness", "master_stiffness",
                 "narrow_phase"}
_TOP_KEYS = {"material", "part", "wall", "solver", "output", "contact", "cylinder"}


@dataclass
class PartSpec:
    name: str
    material: str
    geometry: str  # one of GEOMETRY_KEYS
    source: object  # dict for sphere/box, Path for stl/mesh, or a TetMesh given from Python
    mesh_size: float | None = None
    velocity: tuple = (0.0, 0.0, 0.0)
    element: str | None = None
    mass_scaling: dict | None = None


@dataclass
class WallSpec:
    name: str
    point: tuple
    normal: tuple
    displacement: dict | None = None
    velocity: tuple | None = None
    friction: float = 0.0
    penalty_scale: float | None = None
    parts: list | None = None
    tau_max: float | None = None
    stiffness: str = "geometric"


@dataclass
class CylinderSpec:
    """A fixed rigid cylinder (``[[cylinder]]``): a die (``side = "inside"``) or a mandrel."""

    name: str
    point: tuple
    axis: tuple
    radius: float
    side: str = "inside"
    friction: float = 0.0
    tau_max: float | None = None
    penalty_scale: float | None = None
    parts: list | None = None


@dataclass
class SolverSpec:
    duration: float
    element: str = "tet4-anp"
    dt_safety: float = 0.9
    bulk_viscosity: tuple = (0.06, 1.2)
    mass_scaling: dict | None = None
    dt: float | None = None
    contact_mass_scaling: bool = False  # mass added to the nodes in contact (solver.contact_mass)
    threads: int | None = None
    initial_overlap: str = "error"
    renumber: bool = True


@dataclass
class OutputSpec:
    dir: Path | None = None
    history_every: int = 20
    fields_every: int = 0


# shares WallSpec's option fields by name only (particle pairs, not a wall): kept separate
@dataclass
class ContactSpec:
    friction: float = 0.0
    penalty_scale: float | None = None
    tau_max: float | None = None
    skin: float | None = None
    pairs: list | None = None
    stiffness: str = "geometric"
    master_stiffness: str = "nodal"  # contact.penalty.DEFAULT_MASTER_STIFFNESS, or "facet"
    narrow_phase: str = "all"  # contact.penalty.DEFAULT_NARROW_PHASE, or "active"


@dataclass
class Scene:
    materials: dict
    parts: list[PartSpec]
    walls: list[WallSpec] = field(default_factory=list)
    solver: SolverSpec = field(default_factory=lambda: SolverSpec(duration=1e-4))
    output: OutputSpec = field(default_factory=OutputSpec)
    contact: ContactSpec | None = None
    base_dir: Path = field(default_factory=Path.cwd)
    raw: dict = field(default_factory=dict, repr=False)
    cylinders: list[CylinderSpec] = field(default_factory=list)

    # -- loading -------------------------------------------------------------------------------
    @classmethod
    def from_toml(cls, path: str | Path) -> "Scene":
        path = Path(path)
        if not path.is_file():
            raise InputError("scene", f"file {path} does not exist")
        try:
            data = tomllib.loads(path.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise InputError("scene", f"{path} is not valid TOML: {exc}") from None
        return cls.from_dict(data, base_dir=path.parent)

    @classmethod
    def from_dict(cls, data: dict, base_dir: str | Path | None = None) -> "Scene":
        base = Path(base_dir) if base_dir is not None else Path.cwd()
        if not isinstance(data, dict):
            raise InputError("scene", "must be a table (dict)")
        _no_unknown(data, _TOP_KEYS, "scene")
        materials = {}
        mats = data.get("material", {})
        if not isinstance(mats, dict) or not mats:
            raise InputError("material", "the scene defines no material", "add a [material.NAME] table")
        for name, m in mats.items():
            _name(name, "material", "a [material.NAME] table")
            materials[name] = _material(name, m)
            if not math.isfinite(materials[name].wave_speed()):
                raise InputError(f"material.{name}.E", "E / density overflows the wave speed sqrt((K + 4 mu / 3) / rho)",
                                 "E is in MPa and density in t/mm^3 (MCC: 1500.0 and 1.48e-9)")
        parts_raw = _tables(data, "part")
        if not parts_raw:
            raise InputError("part", "the scene has no parts", "add at least one [[part]]")
        solver = _solver(data.get("solver", {}))
        parts = [_part(i, p, materials, base, solver.duration) for i, p in enumerate(parts_raw)]
        names = [p.name for p in parts]
        if len(set(names)) != len(names):
            raise InputError("part.name", f"part names must be unique, got {names}")
        for p in parts:
            _speed_within_reach(math.hypot(*p.velocity), materials[p.material].wave_speed(), f"part.{p.name}.velocity")
        slowest = min(materials[p.material].wave_speed() for p in parts)
        walls = [_wall(i, w, names, solver.duration, slowest) for i, w in enumerate(_tables(data, "wall"))]
        wnames = [w.name for w in walls]
        if len(set(wnames)) != len(wnames):
            raise InputError("wall.name", f"wall names must be unique, got {wnames}")
        cylinders = [_cylinder(i, c, names) for i, c in enumerate(_tables(data, "cylinder"))]
        cnames = [c.name for c in cylinders]
        if len(set(cnames)) != len(cnames):
            raise InputError("cylinder.name", f"cylinder names must be unique, got {cnames}")
        output = _output(data.get("output", {}), base)
        contact = _contact(data["contact"], names) if "contact" in data else None
        return cls(materials=materials, parts=parts, walls=walls, solver=solver, output=output,
                   contact=contact, base_dir=base, raw=data, cylinders=cylinders)

    # -- building ------------------------------------------------------------------------------
    def build_meshes(self) -> list:
        return [_mesh_of(p) for p in self.parts]

    def build_model(self, meshes=None):
        from mpfem.solver.model import PartInput, build_model

        meshes = meshes if meshes is not None else self.build_meshes()
        inputs = [PartInput(name=p.name, mesh=mesh, material=self.materials[p.material],
                            element=p.element or self.solver.element, velocity=p.velocity,
                            mass_scaling=p.mass_scaling)
                  for p, mesh in zip(self.parts, meshes)]
        return build_model(inputs, bulk_viscosity=self.solver.bulk_viscosity,
                           mass_scaling=self.solver.mass_scaling, dt_safety=self.solver.dt_safety,
                           renumber=self.solver.renumber)

    def build_model_clear_of_overlaps(self) -> tuple:
        """(model, notes): with solver.initial_overlap = "shrink", the parts that overlap another
        are shrunk about their centroids until no surface node penetrates another part (the
        factors go in the notes); an InputError if that needs more than MAX_SHRINK."""
        model = self.build_model()
        if self.solver.initial_overlap != "shrink" or self.contact is None or len(self.parts) < 2:
            return model, []
        import numpy as np

        from mpfem.mesh.core import TetMesh

        meshes = self.build_meshes()
        radii = np.array([float(np.cbrt(3.0 * m.volume() / (4.0 * np.pi))) for m in meshes])
        factors = np.ones(len(meshes))
        for _ in range(SHRINK_ROUNDS):
            report = self._contact_term().initial_overlaps(model)
            depth = report["max_penetration"]
            if depth <= 0.0:
                shrunk = np.flatnonzero(factors < 1.0)
                return model, ([f"initial overlaps resolved by shrinking {len(shrunk)} overlapping part(s) about "
                                f"their centroids by up to {1.0 - factors.min():.2%} ("
                                + ", ".join(self.parts[i].name for i in shrunk) + ")"] if shrunk.size else [])
            parts = np.asarray(report["parts"], dtype=np.int64)
            step = 1.0 - SHRINK_MARGIN * depth / radii[parts].min()
            if 1.0 - factors[parts].min() * step > MAX_SHRINK:
                names = ", ".join(repr(self.parts[i].name) for i in parts)
                raise InputError("solver.initial_overlap",
                                 f"parts {names} overlap by up to {depth:.3g} mm ({report['pairs']} penetrating "
                                 f"surface nodes): clearing that needs shrinking them by about "
                                 f"{1.0 - factors[parts].min() * step:.1%}, more than the {MAX_SHRINK:.0%} 'shrink' "
                                 "allows", "separate the particles in the input by the overlap, or set "
                                 "solver.initial_overlap = 'warn' (the overlap is pushed out gently during the "
                                 "first half of the run)")
            factors[parts] *= step
            shrunk = []
            for m, f in zip(meshes, factors):
                c = m.points.mean(axis=0)
                shrunk.append(TetMesh(c + f * (m.points - c), m.tets))
            model = self.build_model(shrunk)
        raise InputError("solver.initial_overlap", f"parts still overlap after shrinking by {1 - factors.min():.1%}",
                         "separate the particles in the input")

    def _contact_term(self):
        from mpfem.contact.penalty import ParticleContact

        c = self.contact
        kwargs = {k: getattr(c, k) for k in ("penalty_scale", "tau_max", "skin") if getattr(c, k) is not None}
        return ParticleContact(friction=c.friction, pairs=c.pairs, stiffness=c.stiffness,
                               master_stiffness=c.master_stiffness, narrow_phase=c.narrow_phase, **kwargs)

    def build_terms(self) -> list:
        from mpfem.contact.walls import DEFAULT_WALL_PENALTY_SCALE, CylinderWall, RigidWall, WallMotion
        import numpy as np

        terms = []
        for w in self.walls:
            motion = WallMotion(duration=self.solver.duration)
            if w.velocity is not None:
                motion.velocity = np.asarray(w.velocity, dtype=np.float64)
            elif w.displacement is not None:
                d = w.displacement
                direction = np.asarray(d["direction"], dtype=np.float64)
                motion.direction = direction / np.linalg.norm(direction)
                motion.total = float(d["total"])
                motion.amplitude = d.get("amplitude", "smooth")
                motion.duration = float(d.get("duration", self.solver.duration))
            terms.append(RigidWall(w.name, w.point, w.normal, motion, friction=w.friction,
                                   penalty_scale=w.penalty_scale or (None if w.stiffness == "mass" else DEFAULT_WALL_PENALTY_SCALE),
                                   parts=w.parts, tau_max=w.tau_max, stiffness=w.stiffness))
        for c in self.cylinders:
            terms.append(CylinderWall(c.name, c.point, c.axis, c.radius, side=c.side, friction=c.friction,
                                      tau_max=c.tau_max, penalty_scale=c.penalty_scale or DEFAULT_WALL_PENALTY_SCALE,
                                      parts=c.parts))
        if self.contact is not None and len(self.parts) > 1:
            terms.append(self._contact_term())
        return terms

    def simulation(self, out_dir=None, progress=None, **overrides):
        from mpfem.solver.simulation import Simulation

        model, notes = self.build_model_clear_of_overlaps()
        out = Path(out_dir) if out_dir is not None else self.output.dir
        s = self.solver
        overlap = "warn" if s.initial_overlap == "shrink" else s.initial_overlap
        spec = {"builder": "scene", "scene": self.raw, "base_dir": str(self.base_dir),
                "out_dir": None if out is None else str(out),
                "overrides": {k: v for k, v in overrides.items() if not callable(v)}}
        return Simulation(model, self.build_terms(), duration=s.duration, dt_safety=s.dt_safety, dt=s.dt,
                          history_every=self.output.history_every, fields_every=self.output.fields_every,
                          out_dir=out, threads=s.threads, progress=progress, initial_overlap=overlap,
                          notes=notes, spec=spec, contact_mass_scaling=s.contact_mass_scaling, **overrides)


# -- validation helpers ------------------------------------------------------------------------
#: Refuse a wall (or a part's initial velocity) faster than this multiple of the slowest
#: material's dilatational wave speed c_d. At c_d a wall already drives a shock ahead of it
#: (quasi-static compaction runs at v << c_d; the stability suite's fastest impact is 0.95 c_d);
#: at 10 c_d the wall-travel bound (WALL_TRAVEL_FRACTION = 0.2 of a surface altitude h per
#: increment) gives dt = 0.2 h / (10 c_d), 1/50 of the element increment h / c_d, and beyond it
#: no element can follow the wall while the increment shrinks in proportion to the speed (to
#: 1e-300 s and an endless run for a travel of 1e300 mm).
WALL_SPEED_LIMIT = 10.0
#: Refuse a mesh estimated above this many tetrahedra: at the ~2 kB of model and state per
#: element of docs/performance.md it would need 100 GB (the thesis's models have ~1e5).
MAX_ELEMENTS = 50_000_000
#: A regular tetrahedron of edge h has volume h^3 / (6 sqrt(2)): a body of volume V meshed
#: at edge h holds about 6 sqrt(2) V / h^3 tetrahedra.
TETS_PER_EDGE_CUBE = 6.0 * math.sqrt(2.0)
#: Lengths and coordinates (mm) beyond a kilometre are refused: no compact or particle is that
#: large, and the squares and products the solver forms of them (areas, the broad phase's
#: squared skin, penalty stiffness k ~ K A^2 / V) must stay far inside float64's range.
MAX_LENGTH = 1e6
#: Largest penalty_scale (walls and contact): the stable increment falls like 1 / sqrt(scale), so
#: at 1e12 the springs alone cut it a millionfold, where the step loop calls an increment
#: collapsed (mpfem.solver.guard.DT_COLLAPSE_FRACTION); the defaults are 3 (walls) and 10 (contact).
MAX_PENALTY_SCALE = 1e12
#: Largest bulk-viscosity coefficient: the linear one is the damping ratio of the highest mode
#: (Abaqus: dt = (2 / omega) (sqrt(1 + b1^2) - b1)), so at 100 the increment is already 1/200 of
#: the undamped one; the quadratic one is bounded alike. Abaqus's defaults are 0.06 and 1.2.
MAX_BULK_VISCOSITY = 100.0
_MASS_SCALING_FIX = "a table with one key: { factor = f >= 1 } or { target_dt = s > 0 }"


def _is_number(v) -> bool:
    """A finite int or float (not a bool; an int beyond float range counts as infinite)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _tables(data: dict, key: str) -> list:
    """The array of tables ``[[key]]`` (a single table counts as one), each checked later."""
    raw = data.get(key, [])
    if isinstance(raw, dict):
        return [raw]
    if not isinstance(raw, list):
        raise InputError(key, f"must be an array of tables [[{key}]], got {raw!r}")
    return raw


def _no_unknown(d: dict, allowed: set, where: str):
    unknown = sorted(set(d) - allowed)
    if unknown:
        raise InputError(f"{where}.{unknown[0]}", "unknown key", f"allowed keys: {', '.join(sorted(allowed))}")


def _name(v, where: str, what: str) -> str:
    if not isinstance(v, str) or not v:
        raise InputError(where, f"must be a non-empty string, got {v!r}", f"name {what} with a string")
    return v


def _string(d, key, where, default, choices):
    v = d.get(key, default)
    if not isinstance(v, str) or v not in choices:
        raise InputError(f"{where}.{key}", f"unknown option {v!r}", f"use one of {', '.join(map(repr, choices))}")
    return v


def _stiffness(d, where):
    """"geometric" (k = f K A^2 / V, the default) or "mass" (k = s m / dt^2)."""
    from mpfem.contact.penalty import STIFFNESS_KINDS

    kind = d.get("stiffness", "geometric")
    if kind not in STIFFNESS_KINDS:
        raise InputError(f"{where}.stiffness", f"must be one of {list(STIFFNESS_KINDS)}, got {kind!r}",
                         '"geometric" (k = f K A^2 / V) or "mass" (k = s m / dt^2, contact never cuts the increment)')
    return kind


def _master_stiffness(c):
    """The master side's stiffness of a contact pair: "nodal" (the default) or "facet"."""
    from mpfem.contact.penalty import DEFAULT_MASTER_STIFFNESS, MASTER_STIFFNESS_KINDS

    return _string(c, "master_stiffness", "contact", DEFAULT_MASTER_STIFFNESS, MASTER_STIFFNESS_KINDS)


def _narrow_phase(c):
    """Which pair slots the narrow phase visits: "all" (the default) or "active"."""
    from mpfem.contact.penalty import DEFAULT_NARROW_PHASE, NARROW_PHASE_KINDS

    return _string(c, "narrow_phase", "contact", DEFAULT_NARROW_PHASE, NARROW_PHASE_KINDS)


def _penalty_scale(d, where):
    scale = _number(d, "penalty_scale", where, positive=True)
    if scale is not None and scale > MAX_PENALTY_SCALE:
        raise InputError(f"{where}.penalty_scale", f"must be at most {MAX_PENALTY_SCALE:g}, got {scale!r}",
                         "the increment falls like 1 / sqrt(penalty_scale); the defaults are 3 (walls), 10 (contact)")
    return scale


def _table(d, key, where, fix):
    v = d.get(key)
    if v is not None and not isinstance(v, dict):
        raise InputError(f"{where}.{key}", f"must be a table, got {v!r}", fix)
    return v


def _number(d, key, where, default=None, positive=False, required=False, minimum=None, length=False):
    if key not in d:
        if required:
            raise InputError(f"{where}.{key}", "is required")
        return default
    v = d[key]
    if not _is_number(v):
        raise InputError(f"{where}.{key}", f"must be a finite number, got {v!r}")
    if positive and not v > 0:
        raise InputError(f"{where}.{key}", f"must be positive, got {v!r}")
    if minimum is not None and v < minimum:
        raise InputError(f"{where}.{key}", f"must be >= {minimum}, got {v!r}")
    if length:
        _within_reach((v,), f"{where}.{key}")
    return float(v)


def _within_reach(values, where):
    if any(abs(c) > MAX_LENGTH for c in values):
        raise InputError(where, f"{values if len(values) > 1 else values[0]!r} mm is beyond {MAX_LENGTH:g} mm",
                         "lengths are in mm: check the units")


def _integer(d, key, where, default, minimum):
    v = d.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise InputError(f"{where}.{key}", f"must be an integer >= {minimum}, got {v!r}")
    return v


def _vector(d, key, where, default=None, length=False):
    if key not in d:
        return default
    v = d[key]
    if not isinstance(v, (list, tuple)) or len(v) != 3 or not all(_is_number(c) for c in v):
        raise InputError(f"{where}.{key}", f"must be a list of 3 finite numbers, got {v!r}")
    if length:
        _within_reach(tuple(v), f"{where}.{key}")
    return tuple(float(c) for c in v)


def _unit(v: tuple) -> tuple:
    """v / |v|, by hypot so that components of 1e300 do not overflow."""
    length = math.hypot(*v)
    return tuple(c / length for c in v)


def _mass_scaling(d, where, duration):
    """A { factor } or { target_dt } table; ``duration`` (s) bounds the target increment."""
    ms = _table(d, "mass_scaling", where, _MASS_SCALING_FIX)
    if ms is None:
        return None
    where = f"{where}.mass_scaling"
    if len(ms) != 1 or not set(ms) <= {"factor", "target_dt"}:
        raise InputError(where, f"expected exactly one of 'factor' or 'target_dt', got {sorted(ms)}", _MASS_SCALING_FIX)
    if "factor" in ms:
        from mpfem.solver.model import MAX_MASS_SCALING_FACTOR

        factor = _number(ms, "factor", where, minimum=1.0)
        if factor > MAX_MASS_SCALING_FACTOR:
            raise InputError(f"{where}.factor", f"must be at most {MAX_MASS_SCALING_FACTOR:g}, got {factor!r}",
                             "a factor f lengthens the increment by sqrt(f) only")
        return {"factor": factor}
    target = _number(ms, "target_dt", where, positive=True)
    if target > duration:
        raise InputError(f"{where}.target_dt", f"{target!r} s is longer than the run (solver.duration = {duration!r} s)",
                         "a target increment is a small fraction of the duration, e.g. 2e-8 s")
    return {"target_dt": target}


def _speed_within_reach(speed, wave_speed, where, what="speed", whose="the part's material"):
    """Refuse a ``speed`` (mm/s) above WALL_SPEED_LIMIT times ``wave_speed`` (mm/s)."""
    if speed > WALL_SPEED_LIMIT * wave_speed:
        raise InputError(where, f"{what} {speed:.3g} mm/s is {speed / wave_speed:.3g} x the dilatational wave "
                                f"speed c_d = {wave_speed:.3g} mm/s of {whose}; no explicit run can follow it",
                         f"keep it below {WALL_SPEED_LIMIT:g} c_d (quasi-static compaction runs far below c_d): "
                         "check the units (mm, s) and lengthen the duration")


def _material(name, m):
    where = f"material.{name}"
    if not isinstance(m, dict):
        raise InputError(where, f"must be a table, got {m!r}")
    _no_unknown(m, _MATERIAL_KEYS, where)
    model = _string(m, "model", where, "elastic", tuple(sorted(MATERIALS)))
    E = _number(m, "E", where, required=True)
    nu = _number(m, "nu", where, required=True)
    rho = _number(m, "density", where, required=True)
    if model == "j2":
        if "hardening" not in m:
            raise InputError(f"{where}.hardening", "is required for model = 'j2'",
                             "rows of (equivalent plastic strain, yield stress MPa), e.g. [[0.0, 45.0]]")
        from mpfem.material.base import BEYOND_TABLE

        return J2(E=E, nu=nu, density=rho, hardening=_hardening(m["hardening"], where),
                  beyond_table=_string(m, "beyond_table", where, "constant", BEYOND_TABLE), name=name)
    for key in ("hardening", "beyond_table"):
        if key in m:
            raise InputError(f"{where}.{key}", "only applies to model = 'j2'")
    return Elastic(E=E, nu=nu, density=rho, name=name)


def _hardening(t, where):
    fix = "rows of (equivalent plastic strain, yield stress MPa), e.g. [[0.0, 45.0], [0.5, 100.0]]"
    if not isinstance(t, (list, tuple)) or not t:
        raise InputError(f"{where}.hardening", f"must be a non-empty list of rows, got {t!r}", fix)
    for r in t:
        if not isinstance(r, (list, tuple)) or len(r) != 2 or not all(_is_number(c) for c in r):
            raise InputError(f"{where}.hardening", f"every row must be two finite numbers, got {r!r}", fix)
    return tuple((float(a), float(b)) for a, b in t)


def _too_many_elements(estimate, where: str):
    if not estimate <= MAX_ELEMENTS:
        text = f"about {estimate:.3g}" if estimate < 1e300 else "more than 1e300"
        raise InputError(where, f"would mesh into {text} tetrahedra (more than {MAX_ELEMENTS:.0e})",
                         "use a coarser mesh_size or fewer divisions")


def _named_table(i, t, kind, keys):
    """(name, where) of the i-th [[kind]] table ``t``, checked to be a table with only ``keys``."""
    where = f"{kind}[{i}]"
    if not isinstance(t, dict):
        raise InputError(where, f"must be a table, got {t!r}")
    _no_unknown(t, keys, where)
    name = _name(t.get("name", f"{kind}{i}"), f"{where}.name", f"the {kind}")
    return name, f"{kind}.{name}"


def _point_and_direction(t, where, key, need_fix, zero_fix):
    """(point (mm), direction ``key``) of table ``t``: both required, the direction not zero."""
    point = _vector(t, "point", where, length=True)
    direction = _vector(t, key, where)
    if point is None or direction is None:
        raise InputError(where, f"needs point and {key}", need_fix)
    if math.hypot(*direction) == 0:
        raise InputError(f"{where}.{key}", "has zero length", zero_fix)
    return point, direction


def _part(i, p, materials, base, duration):
    name, where = _named_table(i, p, "part", _PART_KEYS)
    mat = p.get("material")
    if not isinstance(mat, str) or mat not in materials:
        raise InputError(f"{where}.material", f"unknown material {mat!r}",
                         f"define [material.NAME] and name it here, one of {sorted(materials)}")
    geo = [k for k in GEOMETRY_KEYS if k in p]
    if len(geo) != 1:
        raise InputError(where, f"needs exactly one geometry of {GEOMETRY_KEYS}, got {geo or 'none'}")
    kind = geo[0]
    mesh_size = _number(p, "mesh_size", where, positive=True, length=True)
    src = p[kind]
    if kind == "sphere":
        if not isinstance(src, dict):
            raise InputError(f"{where}.sphere", "must be a table { radius, center }")
        _no_unknown(src, {"radius", "center", "surface_size"}, f"{where}.sphere")
        radius = _number(src, "radius", f"{where}.sphere", positive=True, required=True, length=True)
        _vector(src, "center", f"{where}.sphere", length=True)
        surface = _number(src, "surface_size", f"{where}.sphere", positive=True, length=True)
        if mesh_size is None:
            raise InputError(f"{where}.mesh_size", "is required for a sphere (target tet edge, mm)")
        cells = radius / min(mesh_size, surface or mesh_size)  # edges per radius
        _too_many_elements(TETS_PER_EDGE_CUBE * 4.0 / 3.0 * math.pi * cells**3 if cells < MAX_ELEMENTS else math.inf,
                           where)
    elif kind == "box":
        if not isinstance(src, dict):
            raise InputError(f"{where}.box", "must be a table { lengths, origin, divisions }")
        _no_unknown(src, {"lengths", "origin", "divisions"}, f"{where}.box")
        lengths = _vector(src, "lengths", f"{where}.box", length=True)
        if lengths is None or min(lengths) <= 0:
            raise InputError(f"{where}.box.lengths", "needs three positive edge lengths (mm)")
        _vector(src, "origin", f"{where}.box", length=True)
        div = src.get("divisions")
        if div is None:
            if mesh_size is None:
                raise InputError(f"{where}", "a box needs box.divisions or mesh_size")
            cells = [L / mesh_size for L in lengths]
            div = [max(1, round(n)) if n < MAX_ELEMENTS else MAX_ELEMENTS for n in cells]
        elif (not isinstance(div, list) or len(div) != 3
              or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in div)):
            raise InputError(f"{where}.box.divisions", f"must be three integers >= 1, got {div!r}")
        _too_many_elements(6 * math.prod(div), where)  # an int: exact however large
    elif kind in ("stl", "mesh"):
        from mpfem.mesh.core import TetMesh

        if isinstance(src, (str, Path)):
            src = Path(src)
            src = src if src.is_absolute() else base / src
            if not src.is_file():
                raise InputError(f"{where}.{kind}", f"file {src} does not exist")
        elif kind == "stl" or not isinstance(src, TetMesh):
            raise InputError(f"{where}.{kind}", f"must be a file path, got {src!r}")
        if kind == "stl" and mesh_size is None:
            raise InputError(f"{where}.mesh_size", "is required to mesh an STL surface (target tet edge, mm)")
    velocity = _vector(p, "velocity", where, (0.0, 0.0, 0.0))
    element = None
    if "element" in p:
        from mpfem.solver.model import ELEMENTS

        element = _string(p, "element", where, None, ELEMENTS)
    return PartSpec(name=name, material=mat, geometry=kind, source=src, mesh_size=mesh_size, velocity=velocity,
                    element=element, mass_scaling=_mass_scaling(p, where, duration))


def _wall(i, w, part_names, duration, wave_speed):
    """A [[wall]] table; ``duration`` is solver.duration (s), ``wave_speed`` the slowest
    material's dilatational wave speed (mm/s), which the wall's speed must stay within reach of."""
    name, where = _named_table(i, w, "wall", _WALL_KEYS)
    point, normal = _point_and_direction(w, where, "normal", "normal points into the material",
                                         "give a vector pointing into the material")
    disp = w.get("displacement")
    vel = _vector(w, "velocity", where)
    if disp is not None and vel is not None:
        raise InputError(where, "give displacement or velocity, not both")
    if disp is not None:
        from mpfem.amplitude import SMOOTH_STEP_PEAK

        dw = f"{where}.displacement"
        if not isinstance(disp, dict):
            raise InputError(dw, "must be a table { direction, total, amplitude }")
        _no_unknown(disp, {"direction", "total", "amplitude", "duration"}, dw)
        d = _vector(disp, "direction", dw)
        if d is None or math.hypot(*d) == 0:
            raise InputError(f"{dw}.direction", "needs a non-zero vector")
        total = _number(disp, "total", dw, required=True)
        travel_time = _number(disp, "duration", dw, duration, positive=True)
        amp = _string(disp, "amplitude", dw, "smooth", ("smooth", "linear"))
        disp = {"direction": _unit(d), "total": total, "amplitude": amp, "duration": travel_time}
        peak = (SMOOTH_STEP_PEAK if amp == "smooth" else 1.0) * abs(total) / travel_time
        _speed_within_reach(peak, wave_speed, f"{dw}.total", f"peak wall speed {'1.875 ' if amp == 'smooth' else ''}"
                            "|total| / duration =", "the slowest material")
    if vel is not None:
        _speed_within_reach(math.hypot(*vel), wave_speed, f"{where}.velocity", whose="the slowest material")
    friction = _number(w, "friction", where, 0.0, minimum=0.0)
    return WallSpec(name=name, point=point, normal=_unit(normal), displacement=disp, velocity=vel,
                    friction=friction, penalty_scale=_penalty_scale(w, where), parts=_part_list(w, where, part_names),
                    tau_max=_number(w, "tau_max", where, positive=True), stiffness=_stiffness(w, where))


def _part_list(w, where, part_names):
    """The optional ``parts`` list of a wall or cylinder: names of parts."""
    parts = w.get("parts")
    if parts is not None:
        if not isinstance(parts, list):
            raise InputError(f"{where}.parts", f"must be a list of part names, got {parts!r}")
        for p in parts:
            if not isinstance(p, str) or p not in part_names:
                raise InputError(f"{where}.parts", f"unknown part {p!r}", f"parts are {part_names}")
    return parts


def _cylinder(i, c, part_names):
    """A [[cylinder]] table: a fixed rigid cylinder (die or mandrel), optionally with friction."""
    name, where = _named_table(i, c, "cylinder", _CYLINDER_KEYS)
    point, axis = _point_and_direction(c, where, "axis", "a point on the axis (mm) and its direction",
                                       "give the direction of the cylinder's axis")
    radius = _number(c, "radius", where, positive=True, required=True, length=True)
    side = _string(c, "side", where, "inside", ("inside", "outside"))
    return CylinderSpec(name=name, point=point, axis=_unit(axis), radius=radius, side=side,
                        friction=_number(c, "friction", where, 0.0, minimum=0.0),
                        tau_max=_number(c, "tau_max", where, positive=True),
                        penalty_scale=_penalty_scale(c, where), parts=_part_list(c, where, part_names))


def _solver(s):
    where = "solver"
    if not isinstance(s, dict):
        raise InputError(where, f"must be a table, got {s!r}")
    _no_unknown(s, _SOLVER_KEYS, where)
    duration = _number(s, "duration", where, positive=True, required=True)
    from mpfem.solver.model import ELEMENTS

    element = _string(s, "element", where, "tet4-anp", ELEMENTS)
    bv = s.get("bulk_viscosity", (0.06, 1.2))
    if (not isinstance(bv, (list, tuple)) or len(bv) != 2
            or not all(_is_number(b) and 0 <= b <= MAX_BULK_VISCOSITY for b in bv)):
        raise InputError("solver.bulk_viscosity",
                         f"must be [linear, quadratic], two numbers in [0, {MAX_BULK_VISCOSITY:g}], got {bv!r}",
                         "Abaqus default: [0.06, 1.2]")
    threads = s.get("threads")
    if threads is not None:
        threads = _integer(s, "threads", where, None, 1)
    overlap = _string(s, "initial_overlap", where, "error", INITIAL_OVERLAP)
    contact_mass = s.get("contact_mass_scaling", False)
    if not isinstance(contact_mass, bool):
        raise InputError(f"{where}.contact_mass_scaling", f"must be true or false, got {contact_mass!r}",
                         "true adds mass to the nodes in contact so that the penalty springs keep the "
                         "mass-scaling target increment (docs/contact.md)")
    return SolverSpec(duration=duration, element=element, dt_safety=_number(s, "dt_safety", where, 0.9, positive=True),
                      bulk_viscosity=tuple(float(b) for b in bv), mass_scaling=_mass_scaling(s, where, duration),
                      dt=_number(s, "dt", where, positive=True), contact_mass_scaling=contact_mass,
                      threads=threads, initial_overlap=overlap,
                      renumber=_renumber(s, where))


def _renumber(s, where):
    """solver.renumber: nodes and elements in reverse Cuthill-McKee order (default true)."""
    value = s.get("renumber", True)
    if not isinstance(value, bool):
        raise InputError(f"{where}.renumber", f"must be true or false, got {value!r}",
                         "true (the default) renumbers each part in a locality-preserving order, false keeps the mesh's own (docs/performance.md)")
    return value


def _output(o, base):
    if not isinstance(o, dict):
        raise InputError("output", f"must be a table, got {o!r}")
    _no_unknown(o, _OUTPUT_KEYS, "output")
    d = o.get("dir")
    if d is not None:
        if not isinstance(d, (str, Path)) or not str(d):
            raise InputError("output.dir", f"must be a folder path, got {d!r}")
        d = Path(d)
        d = d if d.is_absolute() else base / d
    he = _integer(o, "history_every", "output", 20, 1)
    fe = _integer(o, "fields_every", "output", 0, 0)
    return OutputSpec(dir=d, history_every=he, fields_every=fe)


def _contact(c, part_names):
    if not isinstance(c, dict):
        raise InputError("contact", f"must be a table, got {c!r}")
    _no_unknown(c, _CONTACT_KEYS, "contact")
    friction = _number(c, "friction", "contact", 0.0, minimum=0.0)
    pairs = c.get("pairs")
    if pairs is not None:
        if not isinstance(pairs, list):
            raise InputError("contact.pairs", f"must be a list of [partA, partB], got {pairs!r}")
        for pr in pairs:
            if (not isinstance(pr, list) or len(pr) != 2
                    or any(not isinstance(p, str) or p not in part_names for p in pr)):
                raise InputError("contact.pairs", f"{pr!r} is not a pair of part names", f"parts are {part_names}")
        pairs = [tuple(pr) for pr in pairs]
    return ContactSpec(friction=friction, penalty_scale=_penalty_scale(c, "contact"),
                       tau_max=_number(c, "tau_max", "contact", positive=True),
                       skin=_number(c, "skin", "contact", positive=True, length=True), pairs=pairs,
                       stiffness=_stiffness(c, "contact"), master_stiffness=_master_stiffness(c),
                       narrow_phase=_narrow_phase(c))


def _mesh_of(p: PartSpec):
    from mpfem.mesh.core import TetMesh, read_mesh

    where = f"part.{p.name}"
    if isinstance(p.source, TetMesh):
        return p.source.checked(f"{where}.mesh")
    if p.geometry == "sphere":
        from mpfem.mesh.primitives import sphere

        s = p.source
        return sphere(s["radius"], p.mesh_size, s.get("center", (0.0, 0.0, 0.0)), s.get("surface_size"))
    if p.geometry == "box":
        from mpfem.mesh.primitives import box

        s = p.source
        lengths = s["lengths"]
        div = s.get("divisions") or [max(1, round(L / p.mesh_size)) for L in lengths]
        return box(lengths, div, s.get("origin", (0.0, 0.0, 0.0)))
    if p.geometry == "mesh":
        return read_mesh(p.source, f"{where}.mesh")
    from mpfem.mesh.meshing import mesh_surface
    from mpfem.mesh.stl import load_stl

    surface, _report = load_stl(p.source)
    return mesh_surface(surface.vertices, surface.faces, p.mesh_size, field=f"{where}.stl").mesh


def run(scene, out_dir=None, progress=None):
    """Run a scene (``mpfem.Scene``, a dict, or a TOML path) and return its ``Result``."""
    if not isinstance(scene, Scene):
        scene = Scene.from_toml(scene) if isinstance(scene, (str, Path)) else Scene.from_dict(scene)
    return scene.simulation(out_dir=out_dir, progress=progress).run()


def resume(path, progress=None, stop=None):
    """The ``Simulation`` of a scene run, rebuilt from the spec in its checkpoint (a file or the
    run's folder) and restored to it; ``.run()`` continues it to the same bits as an
    uninterrupted run (same thread count)."""
    from mpfem.io.checkpoint import checkpoint_file, read_checkpoint_spec

    path = checkpoint_file(path)
    spec = read_checkpoint_spec(path)
    if not isinstance(spec, dict) or spec.get("builder") != "scene":
        raise InputError("--resume", f"{path} was not written by a scene run",
                         "resume a compaction with mpfem compact --resume")
    scene = Scene.from_dict(spec["scene"], base_dir=spec["base_dir"])
    sim = scene.simulation(out_dir=spec["out_dir"], progress=progress, **spec["overrides"])
    sim.stop = stop
    sim.restore(path)
    return sim
