"""The packing file: what ``mpfem mesh`` and ``mpfem packing`` write and what scenes load.

A packing is a folder holding one tet mesh per particle and ``packing.json``::

    {"format": "mpfem-packing", "version": 1,
     "box": {"min": [x, y, z], "max": [x, y, z]},             # mm
     "particles": [{"id": 0, "mesh": "particle_000.vtu",       # relative path, tet mesh
                    "surface": "particle_000.stl",             # optional
                    "volume": 0.33,                            # mm^3 (of the tet mesh)
                    "centroid": [x, y, z],                     # mm
                    "radius": 0.43,                            # equivalent-sphere radius, mm
                    "material": "binder"}, ...],               # optional label (absent: one material)
     "relative_density": 0.45,                                 # sum of volumes / box volume
     "periodic": true,                                         # optional: the box is a periodic cell
     "source": "..."}                                          # free text: how it was made

A periodic packing (``mpfem packing --periodic``) has no overlaps across the box's faces either;
its particles are whole, and those whose centre lies near a face reach out of the box (the
periodic cell, ``mpfem.compaction.periodic``, places their images).

Meshes are loaded lazily (``Particle.mesh``), the first time they are asked for.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mpfem.errors import InputError
from mpfem.mesh.core import TetMesh, read_mesh, write_mesh

FORMAT = "mpfem-packing"
VERSION = 1
INDEX_NAME = "packing.json"


@dataclass
class Particle:
    """One particle of a packing: ``volume`` mm^3, ``centroid`` (3,) mm, ``radius`` (equivalent
    sphere) mm. ``mesh_path``/``surface_path`` are absolute once read; the ``TetMesh`` is read on
    first access of ``mesh`` unless it was given."""

    id: int
    volume: float
    centroid: np.ndarray
    radius: float
    mesh_path: Path | None = None
    surface_path: Path | None = None
    #: material label (``mpfem packing --material-fraction``; the compaction file's
    #: ``[material.LABEL]`` table); None: the packing's one material
    material: str | None = None
    _mesh: TetMesh | None = field(default=None, repr=False)
    _surface: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    @property
    def mesh(self) -> TetMesh:
        if self._mesh is None:
            if self.mesh_path is None:
                raise InputError(f"particle {self.id}", "has neither a mesh nor a mesh file")
            self._mesh = read_mesh(self.mesh_path, field=f"particle {self.id} mesh")
        return self._mesh

    @property
    def surface(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(vertices (n, 3) mm, faces (k, 3)) of the particle's surface, or None."""
        if self._surface is None and self.surface_path is not None:
            import trimesh

            s = trimesh.load(self.surface_path, file_type="stl", process=True)
            self._surface = (np.asarray(s.vertices), np.asarray(s.faces))
        return self._surface

    @classmethod
    def from_mesh(cls, id: int, mesh: TetMesh, surface=None) -> "Particle":
        """A particle whose volume, centroid and radius are computed from ``mesh``."""
        vol = mesh.volumes()
        centroid = (mesh.points[mesh.tets].mean(axis=1) * vol[:, None]).sum(axis=0) / vol.sum()
        v = float(vol.sum())
        return cls(int(id), v, centroid, float(np.cbrt(3.0 * v / (4.0 * np.pi))), _mesh=mesh, _surface=surface)


@dataclass
class Packing:
    """Particles in a box: ``box_min``, ``box_max`` (3,) mm; ``relative_density`` = solid volume /
    box volume."""

    box_min: np.ndarray
    box_max: np.ndarray
    particles: list[Particle]
    relative_density: float | None = None
    source: str = ""
    #: a die packing's cylinder: {"diameter", "height" (mm), "axis" (0-2), "centre" (2 coordinates
    #: of the axis across it, mm)}; the relative density is then over pi D^2 H / 4
    cylinder: dict | None = None
    #: the box is a periodic cell (``mpfem packing --periodic``): particles may reach out of it
    periodic: bool = False

    def __post_init__(self):
        self.box_min = np.asarray(self.box_min, dtype=np.float64)
        self.box_max = np.asarray(self.box_max, dtype=np.float64)
        if self.relative_density is None:
            volume = self.box_volume
            if self.cylinder is not None:
                volume = math.pi * self.cylinder["diameter"] ** 2 / 4.0 * self.cylinder["height"]
            self.relative_density = self.solid_volume / volume

    @property
    def n_particles(self) -> int:
        return len(self.particles)

    @property
    def box_volume(self) -> float:
        return float(np.prod(self.box_max - self.box_min))

    @property
    def solid_volume(self) -> float:
        return float(sum(p.volume for p in self.particles))

    @property
    def material_labels(self) -> list[str]:
        """The distinct material labels of the particles, in order of first appearance ([] when
        none is labelled)."""
        return list(dict.fromkeys(p.material for p in self.particles if p.material is not None))

    def meshes(self) -> list[TetMesh]:
        """The particles' tet meshes in particle order (read from disk on first call)."""
        return [p.mesh for p in self.particles]


def write_packing(packing: Packing, folder: str | Path, *, surfaces: bool = True) -> Path:
    """Write ``particle_NNN.vtu`` (and ``particle_NNN.stl`` where a surface is known and
    ``surfaces``) plus ``packing.json`` into ``folder``; returns the json path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    entries = []
    for k, p in enumerate(packing.particles):
        stem = f"particle_{k:03d}"
        write_mesh(p.mesh, folder / f"{stem}.vtu")
        entry = {"id": int(p.id), "mesh": f"{stem}.vtu"}
        if surfaces and p.surface is not None:
            _write_stl(folder / f"{stem}.stl", *p.surface)
            entry["surface"] = f"{stem}.stl"
        entry.update(volume=float(p.volume), centroid=[float(x) for x in p.centroid], radius=float(p.radius))
        if p.material is not None:
            entry["material"] = str(p.material)
        entries.append(entry)
    doc = {"format": FORMAT, "version": VERSION,
           "box": {"min": [float(x) for x in packing.box_min], "max": [float(x) for x in packing.box_max]},
           "particles": entries, "relative_density": float(packing.relative_density), "source": packing.source}
    if packing.cylinder is not None:
        doc["cylinder"] = packing.cylinder
    if packing.periodic:
        doc["periodic"] = True
    path = folder / INDEX_NAME
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path


def _write_stl(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Binary STL (float32), normals from the right-hand rule."""
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), np.finfo(float).tiny)
    rec = np.zeros(len(tri), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec["n"], rec["v"] = normal, tri
    with open(path, "wb") as fh:
        fh.write(b"mpfem particle surface".ljust(80, b" "))
        fh.write(np.uint32(len(tri)).tobytes())
        fh.write(rec.tobytes())


def read_packing(path: str | Path, *, eager: bool = False) -> Packing:
    """Read a packing folder (or its ``packing.json``). Meshes load lazily unless ``eager``."""
    path = Path(path)
    index = path / INDEX_NAME if path.is_dir() else path
    field_name = "packing"
    if not index.is_file():
        raise InputError(field_name, f"{index} does not exist", "give a packing folder written by "
                         "`mpfem mesh` or `mpfem packing`, or its packing.json")
    try:
        doc = json.loads(index.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(field_name, f"{index} is not JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InputError(field_name, f"{index} is not an mpfem packing (format != {FORMAT!r})")
    if doc.get("version") != VERSION:
        raise InputError(field_name, f"{index} has version {doc.get('version')!r}; this mpfem reads {VERSION}")
    try:
        box_min = np.asarray(doc["box"]["min"], dtype=np.float64)
        box_max = np.asarray(doc["box"]["max"], dtype=np.float64)
        raw = list(doc["particles"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(field_name, f"{index}: missing or malformed entry {exc}") from None
    if box_min.shape != (3,) or box_max.shape != (3,) or not np.all(box_max > box_min):
        raise InputError(field_name, f"{index}: box must have min < max in x, y and z (mm)")
    if not raw:
        raise InputError(field_name, f"{index} lists no particles")
    folder = index.parent
    particles = []
    for k, e in enumerate(raw):
        where = f"{index}: particle {k}"
        try:
            mesh_rel = Path(e["mesh"])
            p = Particle(int(e["id"]), float(e["volume"]), np.asarray(e["centroid"], dtype=np.float64),
                         float(e["radius"]), folder / mesh_rel,
                         folder / e["surface"] if e.get("surface") else None,
                         _material_label(e.get("material"), where))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(field_name, f"{where}: missing or malformed entry {exc}") from None
        if mesh_rel.is_absolute():
            raise InputError(field_name, f"{where}: mesh path must be relative to the folder, got {mesh_rel}")
        if not p.mesh_path.is_file():
            raise InputError(field_name, f"{where}: mesh file {p.mesh_path} does not exist")
        if eager:
            p.mesh  # noqa: B018 - reads and checks the mesh now
        particles.append(p)
    ids = [p.id for p in particles]
    if len(set(ids)) != len(ids):
        raise InputError(field_name, f"{index}: particle ids are not unique")
    rd = doc.get("relative_density")
    periodic = doc.get("periodic", False)
    if not isinstance(periodic, bool):
        raise InputError(field_name, f"{index}: periodic must be true or false, got {periodic!r}")
    return Packing(box_min, box_max, particles, None if rd is None else float(rd), str(doc.get("source", "")),
                   _cylinder_record(doc.get("cylinder"), index), periodic)


def _material_label(raw, where: str) -> str | None:
    """A particle's ``material`` entry: absent, or a non-empty string."""
    if raw is None:
        return None
    if not isinstance(raw, str) or not raw:
        raise InputError("packing", f"{where}: material label must be a non-empty string, got {raw!r}",
                         "write labels with `mpfem packing --material-fraction NAME=F,...`")
    return raw


def _cylinder_record(raw, index) -> dict | None:
    """The ``cylinder`` entry of a die packing, checked: diameter, height > 0 (mm), axis 0-2."""
    if raw is None:
        return None
    try:
        rec = {"diameter": float(raw["diameter"]), "height": float(raw["height"]), "axis": int(raw.get("axis", 2)),
               "centre": [float(v) for v in raw["centre"]]}
    except (KeyError, TypeError, ValueError):
        raise InputError("packing.cylinder", f"{index}: needs diameter, height, axis and centre",
                         "write it with `mpfem packing --cylinder D H`") from None
    if not (rec["diameter"] > 0 and rec["height"] > 0 and rec["axis"] in (0, 1, 2) and len(rec["centre"]) == 2):
        raise InputError("packing.cylinder", f"{index}: bad cylinder {raw!r}", "diameter, height > 0 mm, axis 0-2")
    return rec


def default_packing_path() -> Path:
    """Folder of the embedded default packing (27 MCC-like granules, see its README)."""
    return Path(__file__).resolve().parent.parent / "data" / "default_packing"


def default_periodic_packing_path() -> Path:
    """Folder of the embedded default periodic packing (50 MCC-like granules in a periodic box,
    ``mpfem packing --periodic``, see its README): the periodic cell's packing when none is given."""
    return Path(__file__).resolve().parent.parent / "data" / "default_periodic_packing"
