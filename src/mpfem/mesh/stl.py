"""STL surfaces: import, report and repair, validation, decimation, splitting into bodies.

``load_stl``       read a file (binary or ASCII), refusing what is not an STL with the reason
                   (empty, truncated, another format, non-finite coordinates).
``repair_surface`` merge duplicate vertices, drop degenerate and duplicate triangles, make the
                   winding consistent and outward, fill small holes (a fan around the hole's
                   centroid), and say what it did in a ``RepairReport``.
``check_closed``   refuse, with ``InputError``, a surface that is still open (N boundary edges),
                   non-manifold, of zero volume, or self-intersecting.
``decimate``       quadric decimation (fast-simplification through trimesh) to a face count,
                   keeping the volume within a tolerance.
``split_bodies``   connected components; a component inside another (a cavity) is dropped.

Neck splitting of bodies merged at contacts (as CT gives them) is ``mpfem.mesh.ct.split_necks``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from mpfem.errors import InputError
from mpfem.mesh.geometry import crossing_pairs, enclosed_volume, winding_number

#: Holes are filled when their boundary loop has at most this many edges and their patch at most
#: this fraction of the surface's area; larger ones are refused (a fan patch over a big hole would
#: be a silent bad surface).
DEFAULT_MAX_HOLE_EDGES = 32
MAX_HOLE_AREA_FRACTION = 0.01
#: A body whose |volume| is below this fraction of its bounding-box diagonal cubed has zero volume.
ZERO_VOLUME_FRACTION = 1e-6
#: Largest relative volume change accepted from decimation.
DEFAULT_VOLUME_TOLERANCE = 0.02
#: Surfaces with more faces than this skip the self-intersection test (decimate first).
SELF_INTERSECTION_MAX_FACES = 400_000
_BINARY_HEADER = 84
_BINARY_RECORD = 50


@dataclass
class RepairReport:
    """What ``repair_surface`` found and did (counts of vertices, faces, edges)."""

    faces_in: int = 0
    vertices_in: int = 0
    merged_vertices: int = 0
    degenerate_faces: int = 0
    duplicate_faces: int = 0
    flipped_faces: int = 0
    inverted: bool = False
    holes_filled: int = 0
    hole_edges_filled: int = 0
    faces_out: int = 0
    notes: list[str] = field(default_factory=list)

    @property
    def changed(self) -> bool:
        """True when the surface itself was changed. Merging the corners that STL stores once
        per triangle is not a change (every STL needs it)."""
        return bool(self.degenerate_faces or self.duplicate_faces
                    or self.flipped_faces or self.inverted or self.holes_filled)

    def as_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        parts = [f"{self.faces_in} -> {self.faces_out} faces"]
        for name in ("merged_vertices", "degenerate_faces", "duplicate_faces", "flipped_faces", "holes_filled"):
            if getattr(self, name):
                parts.append(f"{name.replace('_', ' ')}: {getattr(self, name)}")
        if self.inverted:
            parts.append("inverted normals turned outward")
        return ", ".join(parts + self.notes)


def _sniff_stl(path: Path, field_name: str) -> None:
    """Refuse files that are not STL before trimesh sees them (trimesh's errors are cryptic)."""
    size = path.stat().st_size
    if size == 0:
        raise InputError(field_name, f"{path} is empty", "export the surface again")
    with open(path, "rb") as fh:
        head = fh.read(min(size, 4096))
    if size >= _BINARY_HEADER:
        n = int(np.frombuffer(head[80:84], dtype="<u4")[0]) if len(head) >= 84 else -1
        if size == _BINARY_HEADER + _BINARY_RECORD * n:
            if n == 0:
                raise InputError(field_name, f"{path} is a binary STL with no triangles")
            return
    text = head.lstrip().lower()
    if text.startswith(b"solid"):
        if b"facet" in head.lower() or size > len(head):
            return
        raise InputError(field_name, f"{path} is an ASCII STL with no facets")
    if size >= _BINARY_HEADER:
        n = int(np.frombuffer(head[80:84], dtype="<u4")[0])
        expected = _BINARY_HEADER + _BINARY_RECORD * n
        if size < expected and n < 10 ** 9 and b"\x00" in head[84:] and _looks_binary(head):
            raise InputError(field_name, f"{path} is truncated: its header announces {n} triangles "
                             f"({expected} bytes) but the file holds {size} bytes", "copy or export it again")
    raise InputError(field_name, f"{path} is not an STL file (neither ASCII 'solid ... facet' nor a "
                     "binary STL whose size matches its triangle count)", "export the surface as STL")


def _looks_binary(head: bytes) -> bool:
    """Binary STL records after the header: float32 triples that are finite and not absurd."""
    body = head[84:84 + _BINARY_RECORD * max(1, (len(head) - 84) // _BINARY_RECORD)]
    if len(body) < _BINARY_RECORD:
        return True
    rec = np.frombuffer(body[: (len(body) // _BINARY_RECORD) * _BINARY_RECORD], dtype=np.uint8)
    rec = rec.reshape(-1, _BINARY_RECORD)[:, :48].copy().view("<f4")
    return bool(np.all(np.isfinite(rec)) and np.all(np.abs(rec) < 1e12))


def load_stl(path: str | Path, *, repair: bool = True, max_hole_edges: int = DEFAULT_MAX_HOLE_EDGES,
             field: str = "stl"):
    """Read an STL file (units: taken as mm) and, with ``repair``, repair it.

    Returns ``(trimesh.Trimesh, RepairReport)``. The surface is not checked for being closed here:
    ``check_closed`` does that (after splitting a packing into bodies, say)."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise InputError(field, f"file {path} does not exist")
    _sniff_stl(path, field)
    try:
        mesh = trimesh.load(path, file_type="stl", process=False, force="mesh")
    except Exception as exc:  # trimesh raises many kinds on malformed files
        raise InputError(field, f"cannot read {path} as STL: {exc}", "export the surface again") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(field, f"{path} holds no triangles")
    if not np.all(np.isfinite(mesh.vertices)):
        raise InputError(field, f"{path} has NaN or infinite vertex coordinates")
    if repair:
        return repair_surface(mesh, max_hole_edges=max_hole_edges)
    return mesh, RepairReport(faces_in=len(mesh.faces), vertices_in=len(mesh.vertices), faces_out=len(mesh.faces))


def _is_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.all(a == b, axis=1) | np.all(np.roll(a, 1, axis=1) == b, axis=1) | np.all(np.roll(a, 2, axis=1) == b, axis=1)


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Closed loops of boundary edges (edges used by one triangle), as vertex sequences in the
    direction the triangles traverse them. Loops through a vertex twice are returned as found."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(e, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    bnd = e[cnt[inv.ravel()] == 1]
    nxt: dict[int, list[int]] = {}
    for a, b in bnd:
        nxt.setdefault(int(a), []).append(int(b))
    loops, seen = [], set()
    for a, b in bnd:
        if (int(a), int(b)) in seen:
            continue
        loop, u, v = [int(a)], int(a), int(b)
        seen.add((u, v))
        while v != loop[0] and len(loop) <= len(bnd):
            loop.append(v)
            cand = [w for w in nxt.get(v, []) if (v, w) not in seen]
            if not cand:
                break
            u, v = v, cand[0]
            seen.add((u, v))
        loops.append(np.array(loop))
    return loops


def _simple_loops(loop: np.ndarray) -> list[np.ndarray]:
    """Split a boundary loop that visits a vertex more than once into simple loops."""
    out, stack, where = [], [], {}
    for x in [int(a) for a in loop]:
        if x in where:
            k = where[x]
            out.append(np.array(stack[k:]))
            for y in stack[k + 1:]:
                del where[y]
            stack = stack[:k + 1]
        else:
            where[x] = len(stack)
            stack.append(x)
    if len(stack) >= 3:
        out.append(np.array(stack))
    return [x for x in out if len(x) >= 3]


def _fill_holes(mesh, max_hole_edges: int, report: RepairReport):
    """Close each small boundary loop (see ``DEFAULT_MAX_HOLE_EDGES``) with a fan around its centroid."""
    import trimesh

    loops = [s for loop in boundary_loops(np.asarray(mesh.faces)) for s in _simple_loops(loop)]
    new_v, new_f = [np.asarray(mesh.vertices)], [np.asarray(mesh.faces)]
    n = len(mesh.vertices)
    total_area = float(mesh.area)
    for loop in loops:
        if len(loop) > max_hole_edges:
            continue
        centre = mesh.vertices[loop].mean(axis=0)
        p, q = mesh.vertices[loop] - centre, mesh.vertices[np.roll(loop, -1)] - centre
        if 0.5 * np.linalg.norm(np.cross(p, q), axis=1).sum() > MAX_HOLE_AREA_FRACTION * total_area:
            continue
        new_v.append(centre[None])
        # the loop runs the way the existing triangles traverse it; the patch runs it backwards
        new_f.append(np.column_stack([np.roll(loop, -1), loop, np.full(len(loop), n)]))
        n += 1
        report.holes_filled += 1
        report.hole_edges_filled += len(loop)
    if report.holes_filled:
        mesh = trimesh.Trimesh(np.concatenate(new_v), np.concatenate(new_f), process=False)
    return mesh


def repair_surface(mesh, *, max_hole_edges: int = DEFAULT_MAX_HOLE_EDGES):
    """Repair a ``trimesh.Trimesh`` (copied): see the module docstring. Returns (mesh, report)."""
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), process=False)
    report = RepairReport(faces_in=len(mesh.faces), vertices_in=len(mesh.vertices))
    nv = len(mesh.vertices)
    mesh.merge_vertices()
    report.merged_vertices = nv - len(mesh.vertices)
    keep = mesh.nondegenerate_faces()
    report.degenerate_faces = int((~keep).sum())
    mesh.update_faces(keep)
    nf = len(mesh.faces)
    mesh.update_faces(mesh.unique_faces())
    report.duplicate_faces = nf - len(mesh.faces)
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise InputError("stl", "no triangle with a non-zero area is left after removing degenerate ones")
    before = np.asarray(mesh.faces).copy()
    trimesh.repair.fix_winding(mesh)
    report.flipped_faces = int((~_is_rotation(before, np.asarray(mesh.faces))).sum())
    mesh = _fill_holes(mesh, max_hole_edges, report)
    # outward per body: a body with negative volume is inside out
    parts = mesh.split(only_watertight=False) if mesh.body_count > 1 else [mesh]
    fixed = []
    for part in parts:
        if part.is_watertight and enclosed_volume(part.vertices, part.faces) < 0:
            part.invert()
            report.inverted = True
        fixed.append(part)
    if len(fixed) > 1:
        mesh = trimesh.util.concatenate(fixed)
    else:
        mesh = fixed[0]
    report.faces_out = len(mesh.faces)
    return mesh, report


def check_closed(mesh, field: str = "stl", *, self_intersection: bool = True) -> float:
    """Refuse a surface the mesher cannot use; return its enclosed volume (mm^3).

    Refused: an open boundary (edges used by one triangle), non-manifold edges (used by three or
    more), zero volume, crossing triangles (self-intersection, or two bodies that overlap)."""
    faces = np.asarray(mesh.faces)
    if len(faces) < 4:
        raise InputError(field, f"{len(faces)} triangles cannot enclose a volume")
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, cnt = np.unique(e, axis=0, return_counts=True)
    open_edges, nonmanifold = int((cnt == 1).sum()), int((cnt > 2).sum())
    if open_edges:
        loops = boundary_loops(faces)
        raise InputError(field, f"the surface is not closed: open boundary of {open_edges} edges in "
                         f"{len(loops)} hole(s), the largest of {max(len(x) for x in loops)} edges",
                         "close the holes in a mesh editor, or raise max_hole_edges to fill them")
    if nonmanifold:
        raise InputError(field, f"{nonmanifold} non-manifold edges (shared by three or more triangles)",
                         "separate the bodies that touch along an edge")
    vol = enclosed_volume(mesh.vertices, faces)
    diag = float(np.linalg.norm(np.ptp(np.asarray(mesh.vertices), axis=0)))
    if abs(vol) <= ZERO_VOLUME_FRACTION * diag ** 3:
        raise InputError(field, f"the surface encloses zero volume ({vol:.3g} mm^3): a flat or "
                         "doubled-up shell", "give a solid body")
    if vol < 0:
        raise InputError(field, f"the surface is inside out (volume {vol:.3g} mm^3)", "repair it first")
    if self_intersection and len(faces) <= SELF_INTERSECTION_MAX_FACES:
        pairs = crossing_pairs(mesh.vertices, faces)
        if len(pairs):
            labels = _face_bodies(faces, len(mesh.vertices))
            across = labels[pairs[:, 0]] != labels[pairs[:, 1]]
            if across.any():
                a, b = labels[pairs[across][0]]
                raise InputError(field, f"bodies {a} and {b} overlap ({int(across.sum())} crossing triangle "
                                 "pairs)", "particles must not overlap; separate them")
            raise InputError(field, f"the surface intersects itself ({len(pairs)} crossing triangle pairs, "
                             f"first: faces {pairs[0, 0]} and {pairs[0, 1]})", "repair it in a mesh editor")
    return vol


def _face_bodies(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Connected-component label of every face (through shared vertices)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rows = np.repeat(np.arange(len(faces)), 3)
    g = coo_matrix((np.ones(rows.size), (rows, faces.ravel())), shape=(len(faces), n_vertices)).tocsr()
    adj = g @ g.T
    return connected_components(adj, directed=False)[1]


def decimate(mesh, target_faces: int, *, volume_tolerance: float = DEFAULT_VOLUME_TOLERANCE,
             field: str = "faces"):
    """Quadric decimation to about ``target_faces`` triangles. Returns (mesh, relative volume change).

    Refuses (``InputError``) a result that is no longer closed or whose volume changed by more than
    ``volume_tolerance`` (relative)."""
    target_faces = int(target_faces)
    if target_faces < 20:
        raise InputError(field, f"{target_faces} faces are too few for a particle", "ask for at least 20")
    if len(mesh.faces) <= target_faces:
        return mesh, 0.0
    try:
        import fast_simplification  # noqa: F401 - trimesh's backend
    except ModuleNotFoundError:
        raise InputError(field, "decimation needs fast-simplification",
                         "pip install 'mpfem[decimate]'") from None
    v0 = enclosed_volume(mesh.vertices, mesh.faces)
    out = mesh.simplify_quadric_decimation(face_count=target_faces)
    out, _ = repair_surface(out, max_hole_edges=0)
    if not out.is_watertight:
        raise InputError(field, f"decimation to {target_faces} faces opened the surface",
                         "ask for more faces")
    dv = enclosed_volume(out.vertices, out.faces) / v0 - 1.0
    if abs(dv) > volume_tolerance:
        raise InputError(field, f"decimation to {target_faces} faces changes the volume by {dv:+.2%} "
                         f"(tolerance {volume_tolerance:.2%})", "ask for more faces")
    return out, float(dv)


def split_bodies(mesh) -> tuple[list, int]:
    """Connected components of a closed surface, largest first, each outward. A component that
    lies inside another is a cavity; cavities are dropped (the particle is taken as solid).

    Returns (bodies, number of cavities dropped)."""
    parts = mesh.split(only_watertight=False)
    parts = sorted(parts, key=lambda p: -abs(enclosed_volume(p.vertices, p.faces)))
    bodies, cavities = [], 0
    for p in parts:
        if enclosed_volume(p.vertices, p.faces) < 0:
            p.invert()
        probe = np.asarray(p.vertices[:1])
        lo, hi = p.bounds
        inside = False
        for b in bodies:
            blo, bhi = b.bounds
            if np.all(lo >= blo) and np.all(hi <= bhi) and winding_number(probe, b.vertices, b.faces)[0] > 0.5:
                inside = True
                break
        if inside:
            cavities += 1
        else:
            bodies.append(p)
    return bodies, cavities
