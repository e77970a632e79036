"""The compaction file (``mpfem compact --config FILE.toml``): every ``CompactionSpec`` field and
the loading programme, in tables a scene user knows. ``default_config_text()`` writes the
defaults as a valid file (``--print-config``); ``read_config`` reads one back into the keyword
arguments of ``CompactionSpec`` (plus the output folder), checking every key and type.

Tables and keys (units and defaults in docs/compaction.md)::

    [material]  model, E, nu, density, hardening, beyond_table
    [material.LABEL]  the same keys, for the particles a packing labels LABEL (a mixture;
                the keys not given are [material]'s); unlabelled particles get [material]
    [contact]   friction, penalty_scale, tau_max, wall_penalty_scale, stiffness, master_stiffness, narrow_phase
    [cell]      kind, packing, axial_axis, diameter, wall_friction
    [solver]    element, dt_safety, bulk_viscosity, mass_scaling, threads, contact_mass_scaling
    [output]    dir, history_every, fields_every, checkpoint_every
    [[step]]    path, to_density, to_strain, to_stress, unload, duration, max_density, probe, probe_strain
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from mpfem.errors import InputError

#: The compaction cells: six rigid walls, the instrumented die (compaction.die), the periodic cell
#: (compaction.periodic).
CELL_KINDS = ("walls", "periodic", "die")

DEFAULT_OUT = "mpfem-out"
#: (table, key) -> CompactionSpec field.
FIELDS = {
    ("material", "model"): "model", ("material", "E"): "E", ("material", "nu"): "nu",
    ("material", "density"): "density", ("material", "hardening"): "hardening",
    ("material", "beyond_table"): "beyond_table",
    ("contact", "friction"): "friction", ("contact", "penalty_scale"): "contact_penalty_scale",
    ("contact", "tau_max"): "tau_max", ("contact", "wall_penalty_scale"): "wall_penalty_scale",
    ("contact", "stiffness"): "stiffness", ("contact", "master_stiffness"): "master_stiffness",
    ("contact", "narrow_phase"): "narrow_phase",
    ("cell", "kind"): "cell", ("cell", "packing"): "packing", ("cell", "axial_axis"): "axial_axis",
    ("cell", "diameter"): "diameter", ("cell", "wall_friction"): "wall_friction",
    ("solver", "element"): "element", ("solver", "dt_safety"): "dt_safety",
    ("solver", "bulk_viscosity"): "bulk_viscosity", ("solver", "mass_scaling"): "mass_scaling",
    ("solver", "threads"): "threads", ("solver", "contact_mass_scaling"): "contact_mass_scaling",
    ("output", "history_every"): "history_every", ("output", "fields_every"): "fields_every",
    ("output", "checkpoint_every"): "checkpoint_every",
}
TABLES = ("material", "contact", "cell", "solver", "output")
STEP_KEYS = ("path", "to_density", "to_strain", "to_stress", "unload", "duration", "max_density", "probe",
             "probe_strain")
#: Keys of a one-step programme that map onto the plain CompactionSpec fields.
ONE_STEP_FIELDS = ("path", "to_density", "to_strain", "to_stress", "duration", "max_density")
#: Comments of --print-config, one per key: meaning, unit, default.
COMMENTS = {
    "model": '"j2" (with hardening) or "elastic"', "E": "Young's modulus, MPa", "nu": "Poisson's ratio",
    "density": "t/mm^3", "hardening": "rows (equivalent plastic strain, yield stress MPa)",
    "beyond_table": '"constant" or "extrapolate" past the last row',
    "friction": "Coulomb coefficient between particles (walls are frictionless)",
    "penalty_scale": "particle contact penalty scale f (k = f K A^2 / V; the die cell's default: 1.25)",
    "tau_max": "cap on the shear traction, MPa (absent: none)",
    "wall_penalty_scale": "wall penalty scale (the die cell's default: 2.5)", "kind": '"walls", "die" or "periodic"',
    "diameter": "die cell: die diameter, mm (absent: the die packing's)",
    "wall_friction": "die cell: Coulomb coefficient of the die wall (punches frictionless)",
    "stiffness": '"geometric" (k = f K A^2 / V) or "mass" (k = 0.1 scale m / dt^2: contact never cuts dt)',
    "master_stiffness": '"nodal" (the master\'s k continuous across its edges) or "facet" (older results)',
    "narrow_phase": '"all" (every pair slot at every step) or "active" (only the slots that may touch: faster)',
    "packing": "packing folder or packing.json (absent: the embedded default)",
    "axial_axis": "0, 1 or 2 (x, y, z)", "element": '"tet4-anp" (averaged nodal pressure) or "tet4"',
    "dt_safety": "fraction of the stable increment", "bulk_viscosity": "[linear, quadratic]",
    "mass_scaling": '{ target_dt = s } or { factor = F } or "none"', "threads": "numba threads (absent: automatic)",
    "contact_mass_scaling": "true: mass added to the nodes in contact, so the springs keep the target dt "
                            "(absent: true where mass_scaling has a target_dt)",
    "dir": f"output folder, relative to this file (absent: --out, default ./{DEFAULT_OUT})",
    "history_every": "history output every N increments",
    "fields_every": "VTU field output every N increments (0: none)",
    "checkpoint_every": "checkpoint every N increments (0: none)",
}


def default_config_text(spec) -> str:
    """``spec`` (a ``CompactionSpec``, e.g. the defaults) as a compaction file (unset options
    commented out)."""
    lines = ["# mpfem compaction file: the defaults (mpfem compact --print-config); see docs/compaction.md"]
    for table in TABLES:
        lines.append(f"\n[{table}]")
        for (tab, key), name in FIELDS.items():
            if tab == table:
                lines.append(_line(key, getattr(spec, name)))
        if table == "output":
            lines.append(_line("dir", None))
        if table == "material":
            lines.append("# a mixture: [material.LABEL] tables with these keys, one per label of the packing")
    step = spec.programme_steps()[0]
    lines.append("\n[[step]]  # a loading programme: steps run in order (add unload = true, to_stress = S ...)")
    for key in STEP_KEYS:
        if key not in ("unload", "probe_strain"):
            lines.append(_line(key, getattr(step, key), _STEP_COMMENTS[key]))
    return "\n".join(lines) + "\n"


_STEP_COMMENTS = {
    "path": "closed-die | iso | sr=R | [r_x, r_y, r_z] (strain-rate ratio, compressive positive)",
    "to_density": "relative density (up to 1.1)", "to_strain": "axial Hencky strain from the initial box",
    "to_stress": "axial Cauchy stress, MPa", "duration": "s (absent: 1.5e-3 s per unit |ln V/V0|)",
    "max_density": "a to_stress step gives up at this relative density",
    "probe": '"moduli": a step of its own, the tangent-moduli probe (+/- probe_strain per axis)',
}


def _line(key: str, value, comment: str | None = None) -> str:
    comment = comment or COMMENTS.get(key, "")
    if value is None:
        return f"# {key} =   # {comment}"
    return f"{key} = {_toml(value)}  # {comment}"


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
    return "[" + ", ".join(_toml(v) for v in value) + "]"


def read_config(path: str | Path) -> dict:
    """Read a compaction file: returns ``{"spec": kwargs of CompactionSpec, "out": folder or None}``.
    Unknown tables or keys and wrong types raise ``InputError`` naming the key path."""
    import tomllib

    path = Path(path)
    if not path.is_file():
        raise InputError("--config", f"no file {path}")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise InputError("--config", f"{path} is not valid TOML: {exc}") from None
    return parse_config(data, base=path.parent)


def parse_config(data: dict, base: Path | None = None) -> dict:
    allowed = set(TABLES) | {"step"}
    for top in data:
        if top not in allowed:
            raise InputError(top, "unknown table", f"tables: {', '.join(sorted(allowed))}")
    spec, out = {}, None
    for table in TABLES:
        t = data.get(table, {})
        if not isinstance(t, dict):
            raise InputError(table, "must be a table")
        keys = {k for (tab, k) in FIELDS if tab == table} | ({"dir"} if table == "output" else set())
        if table == "material":
            t = _material_tables(t, keys, spec)
        for key, value in t.items():
            where = f"{table}.{key}"
            if key not in keys:
                raise InputError(where, "unknown key", f"allowed keys: {', '.join(sorted(keys))}")
            if key == "dir":
                out = _string(value, where)
                continue
            spec[FIELDS[(table, key)]] = _value(FIELDS[(table, key)], value, where)
    if spec.get("packing") is not None and base is not None and not Path(spec["packing"]).is_absolute():
        spec["packing"] = str(base / spec["packing"])
    if out is not None and base is not None and not Path(out).is_absolute():
        out = str(base / out)
    steps = data.get("step")
    if steps is not None:
        if not isinstance(steps, list) or not all(isinstance(s, dict) for s in steps):
            raise InputError("step", "must be an array of tables", "write each step as [[step]]")
        parsed = [_step(i, s) for i, s in enumerate(steps)]
        if len(parsed) == 1 and not parsed[0].get("unload") and "probe" not in parsed[0]:
            spec.update(parsed[0])  # a one-step programme is a plain run
        else:
            spec["steps"] = parsed
    return {"spec": spec, "out": out}


#: The [material] keys a [material.LABEL] table may set (CompactionSpec.materials entries).
MATERIAL_KEYS = ("model", "E", "nu", "density", "hardening", "beyond_table")


def _material_tables(t: dict, keys: set, spec: dict) -> dict:
    """Split [material] into its own keys (returned) and its [material.LABEL] sub-tables, which
    go, checked, into ``spec["materials"]`` as {LABEL: {key: value}}."""
    own, labelled = {}, {}
    for key, value in t.items():
        if isinstance(value, dict) and key not in keys:
            labelled[key] = value
        else:
            own[key] = value
    materials = {}
    for label, table in labelled.items():
        entry = {}
        for key, value in table.items():
            where = f"material.{label}.{key}"
            if key not in MATERIAL_KEYS:
                raise InputError(where, "unknown key", f"allowed keys: {', '.join(MATERIAL_KEYS)}")
            entry[key] = _value(FIELDS[("material", key)], value, where)
        materials[label] = entry
    if materials:
        spec["materials"] = materials
    return own


def material_of_label(spec, label: str | None) -> dict:
    """The scene material (``mpfem.scene`` [material.NAME] keys) of the particles labelled
    ``label`` (None: unlabelled): ``spec.materials[label]`` over the plain [material] keys of
    ``spec`` (a ``CompactionSpec``). Raises ``InputError`` naming the label if it has no table."""
    d = {key: getattr(spec, key) for key in MATERIAL_KEYS}
    if label is not None:
        if label not in (spec.materials or {}):
            have = ", ".join(f"[material.{k}]" for k in spec.materials) if spec.materials else "none"
            raise InputError(f"material.{label}", f"the packing labels particles {label!r} but the compaction "
                             f"file has no [material.{label}] table (tables: {have})",
                             f"add [material.{label}] with model, E, nu, density, hardening")
        d.update(spec.materials[label])
    material = {"model": d["model"], "E": d["E"], "nu": d["nu"], "density": d["density"]}
    if d["model"] == "j2":
        material["hardening"] = [list(r) for r in d["hardening"]]
        material["beyond_table"] = d["beyond_table"]
    return material


def _step(i: int, s: dict) -> dict:
    out = {}
    for key, value in s.items():
        where = f"step[{i}].{key}"
        if key not in STEP_KEYS:
            raise InputError(where, "unknown key", f"allowed keys: {', '.join(STEP_KEYS)}")
        if key == "probe":
            out[key] = _string(value, where)
        elif key == "path":
            if isinstance(value, list):
                out[key] = [_number(c, where) for c in value]
            else:
                out[key] = _string(value, where)
        elif key == "unload":
            if not isinstance(value, bool):
                raise InputError(where, f"must be true or false, got {value!r}")
            out[key] = value
        else:
            out[key] = _number(value, where)
    return out


#: Types of the CompactionSpec fields a file may set.
_NUMBERS = {"E", "nu", "density", "friction", "contact_penalty_scale", "tau_max", "wall_penalty_scale",
            "dt_safety", "diameter", "wall_friction"}
_INTEGERS = {"axial_axis": 0, "history_every": 1, "fields_every": 0, "checkpoint_every": 0, "threads": 1}
_STRINGS = {"model", "beyond_table", "cell", "packing", "element", "stiffness", "master_stiffness", "narrow_phase"}


def _value(name: str, value, where: str):
    if name in _NUMBERS:
        return _number(value, where)
    if name in _INTEGERS:
        if isinstance(value, bool) or not isinstance(value, int) or value < _INTEGERS[name]:
            raise InputError(where, f"must be an integer >= {_INTEGERS[name]}, got {value!r}")
        return value
    if name in _STRINGS:
        return _string(value, where)
    if name == "contact_mass_scaling":
        if not isinstance(value, bool):
            raise InputError(where, f"must be true or false, got {value!r}")
        return value
    if name == "hardening":
        if not isinstance(value, list) or not value or not all(isinstance(r, list) and len(r) == 2 for r in value):
            raise InputError(where, "must be rows of two numbers", "e.g. [[0.0, 40.0], [1.0, 140.0]]")
        return tuple((_number(a, where), _number(b, where)) for a, b in value)
    if name == "bulk_viscosity":
        if not isinstance(value, list) or len(value) != 2:
            raise InputError(where, "must be [linear, quadratic]", "Abaqus default: [0.06, 1.2]")
        return tuple(_number(b, where) for b in value)
    if name == "mass_scaling":
        if value == "none":
            return None
        if not isinstance(value, dict) or len(value) != 1 or next(iter(value)) not in ("target_dt", "factor"):
            raise InputError(where, f"{value!r} is not {{ target_dt = s }}, {{ factor = F }} or \"none\"")
        key, v = next(iter(value.items()))
        return {key: _number(v, f"{where}.{key}")}
    raise AssertionError(name)


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(where, f"must be a finite number, got {value!r}")
    return float(value)


def _string(value, where: str) -> str:
    if not isinstance(value, str):
        raise InputError(where, f"must be a string, got {value!r}")
    return value
