"""Dense random packings of irregular, near-spherical granules in a box, without overlaps.

Algorithm (compression with overlap relaxation, in the spirit of Jodrey & Tory 1985): the granules
(random radii and shapes, fixed random orientations) are first placed by random sequential addition
in a dilute box. The box is then shrunk step by step, every centre scaled affinely with it, and the
overlaps that a step creates are removed (see below). A step whose overlaps
cannot be removed is undone and the step halved; the packing is jammed when the step falls below
``MIN_STEP``, or finished when the target density is reached. Particles are never shrunk.
Overlaps are removed by minimising E = sum max(0, o_ij)^2 (o_ij below) over the centres by
L-BFGS, with the walls as penalty terms of the same form. The box first shrinks in all three directions, then
one direction at a time (edge ratios up to ``max_aspect``), so it adapts to the arrangement.

Non-overlap is exact for the triangulated surfaces that are returned (and meshed): with the support
function h_i(u) = max_v (x_v - c_i) . u over the vertices of granule i, two granules with centre
distance d along u are apart by at least ``d - h_i(u) - h_j(-u)``, since a plane normal to u
separates their convex hulls. Every pair keeps ``d >= h_i(u) + h_j(-u) + particle_gap`` and every
granule keeps ``wall_gap`` to each wall (both mm). The criterion is conservative for non-convex dents.

Periodic box (``periodic=True``, ``mpfem packing --periodic``): no walls; the box is a cell
that tiles space, and the pair criterion above runs over every image of granule j at
c_j + s L (s an integer vector), the images of granule i itself included, so that no two
granules overlap across a face either. Centres are wrapped into [0, L); a granule whose centre
lies near a face is kept (and meshed) whole, reaching out of the box (the periodic cell,
``mpfem.contact.periodic``, places the images itself). Every granule stays smaller than the
smallest edge less ``PERIODIC_EDGE_MARGIN_EDGES`` surface edges (the cell's limit: a particle
smaller than the edge less two contact skins). The compression must reach the target density:
a periodic box has no wall layer, so jamming below it is an ``InputError``.

Relative density = sum of the granules' (polyhedral) volumes / box volume.
"""

from __future__ import annotations

import math

from dataclasses import dataclass, field

import numpy as np

from mpfem.errors import InputError
from mpfem.mesh._packing_kernels import NO_TABLES, pair_overlaps, support_tables
from mpfem.mesh.granule import Granule, random_granule

#: Defaults: MCC granules of the thesis (radius about 0.4-0.45 mm).
DEFAULT_RADIUS = 0.43          # mm, mean granule radius
DEFAULT_RADIUS_SPREAD = 0.05   # relative standard deviation of the radii
DEFAULT_ROUGHNESS = 0.04       # relative RMS deviation of the surface from a sphere
DEFAULT_TARGET_DENSITY = 0.62  # stop compressing here (a small box jams below this)
DEFAULT_WALL_GAP = 0.01        # mm, clearance to every wall
DEFAULT_PARTICLE_GAP = 0.005   # mm, clearance between granules
DEFAULT_SUBDIVISIONS = 2       # icosphere level of the surfaces: 320 triangles, edge ~0.3 R
#: Largest ratio of box edges when the box compresses freely (the thesis's cell: 3.12/2.64 = 1.18).
DEFAULT_MAX_ASPECT = 1.2
#: Radii are drawn from a normal law truncated at this many standard deviations.
RADIUS_TRUNCATION = 2.0
#: Density of the dilute start.
START_DENSITY = 0.15
#: Compression: first relative shrink of the box edge per step, smallest step before "jammed",
#: relaxation iterations allowed per step.
FIRST_STEP = 0.02
MIN_STEP = 2e-4
MAX_RELAX_ITERATIONS = 200
#: The relaxation aims at a gap this much (relative) larger than asked, so the exact check passes...
RELAX_MARGIN = 0.05
#: ... plus this fraction of the mean bounding radius (mm per mm), so that a zero gap is kept too.
RELAX_MARGIN_PER_RADIUS = RELAX_MARGIN * 1e-3
#: The dilute start box holds the largest granule with this relative margin.
START_BOX_MARGIN = 0.01
#: L-BFGS: stored pairs, first step scale (mm of move per mm of gradient: the inverse curvature
#: 1/4 of one pair contact, E = o^2 with both granules moving), Armijo constant, smallest step.
LBFGS_MEMORY = 8
LBFGS_FIRST_SCALE = 0.25
#: Volume of the cylinder inscribed in a D x D x H box over the box's volume.
CYLINDER_IN_BOX = math.pi / 4.0
#: Densest cylinder fill accepted before trying (the box's limit, 0.75, less the empty wall
#: layer of a few particles across the diameter).
MAX_CYLINDER_DENSITY = 0.7
ARMIJO = 1e-4
MIN_LINE_STEP = 1e-12
#: Random sequential addition: attempts per granule before giving up.
RSA_ATTEMPTS = 10000
#: Periodic box: every granule's extent along an axis plus this many mean surface-triangle edges
#: must fit in the box edge. The periodic cell needs a particle smaller than the edge less two
#: contact skins; the default skin is 0.3 median surface edge (contact.penalty), two of them
#: 0.6: one edge leaves room for a larger skin and for the cell's shrinking edges.
PERIODIC_EDGE_MARGIN_EDGES = 1.0
#: Default target density of a periodic box, to be reached: 50 granules jam at 0.589 and 0.591
#: (seeds 0, 1), 8 at 0.561 (seed 1); the wall default (0.62) is a ceiling that walls make them
#: stop below, here jamming is an error, so the default stays below the jams seen.
DEFAULT_PERIODIC_DENSITY = 0.55
#: The 27 integer image shifts {-1, 0, 1}^3 (cells), the zero shift in the middle (index 13).
IMAGE_SHIFTS = np.array([(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)], dtype=np.float64)


#: How ``mesh_packing`` meshes the granules: "template" maps a gmsh mesh of the unit icosphere
#: onto each granule (``template_meshes``), "each" meshes every granule with gmsh.
PACKING_MESHES = ("template", "each")
DEFAULT_PACKING_MESH = "template"
#: Template meshing: one unit-icosphere mesh per geometric bin of the relative element size
#: (size / radius) of this ratio, so a granule's interior size is within sqrt(1.05) - 1 = 2.5 %
#: of the one gmsh would be given on its own.
TEMPLATE_SIZE_RATIO = 1.05
#: A template node is one of the icosphere's vertices when it lies this close to it (gmsh keeps
#: the input vertices of a surface it does not remesh, so their coordinates come back exactly).
TEMPLATE_MATCH_TOLERANCE = 1e-12


@dataclass
class GeneratedPacking:
    """Granules and their surfaces in a box (mm). ``surfaces[i]`` = (vertices (n, 3), faces (k, 3))."""

    granules: list[Granule]
    surfaces: list[tuple[np.ndarray, np.ndarray]]
    box_min: np.ndarray
    box_max: np.ndarray
    volumes: np.ndarray
    relative_density: float
    jammed: bool
    params: dict = field(default_factory=dict)
    cylinder: dict | None = None  # {"diameter", "height" (mm), "axis", "centre" (x, y mm)} of a die packing
    periodic: bool = False  # the box is a periodic cell (granules may reach out of it)


def _candidate_pairs(c, bound, gap, cell=None):
    """Index pairs (i, j) and image shifts (p, 3) mm whose bounding spheres come within ``gap``
    (mm): granule i and the image c_j + shift of granule j. Without ``cell`` (edge lengths, mm)
    the shifts are zero and i < j; with it, every image c_j + s L (s in {-1, 0, 1}^3 of the
    centres wrapped into the cell) once per pair: i < j, or i = j (a granule and its own image)
    with the first non-zero component of s positive."""
    from scipy.spatial import cKDTree

    reach = 2.0 * bound.max() + gap
    if cell is None:
        pairs = cKDTree(c).query_pairs(reach, output_type="ndarray")
        if len(pairs) == 0:
            return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64), np.zeros((0, 3))
        i, j = pairs[:, 0], pairs[:, 1]
        shift = np.zeros((len(i), 3))
    else:
        n = len(c)
        cells = np.floor(c / cell)
        w = c - cells * cell                                 # wrapped into [0, L)
        ext = (w[None, :, :] + IMAGE_SHIFTS[:, None, :] * cell).reshape(-1, 3)
        hits = cKDTree(w).sparse_distance_matrix(cKDTree(ext), reach, output_type="ndarray")
        i, k = hits["i"].astype(np.int64), hits["j"].astype(np.int64)
        j, s = k % n, IMAGE_SHIFTS[k // n]
        first = np.take_along_axis(s, np.argmax(s != 0, axis=1)[:, None], axis=1)[:, 0]
        keep = (i < j) | ((i == j) & (first > 0))
        i, j, s = i[keep], j[keep], s[keep]
        shift = (s + cells[i] - cells[j]) * cell             # c_j + shift = w_j + s L + c_i - w_i
    d = np.linalg.norm(c[j] + shift - c[i], axis=1)
    near = d < bound[i] + bound[j] + gap
    return i[near], j[near], shift[near]


def _pair_overlaps(c, rel, bound, gap, with_gradient=False, cell=None, tables=NO_TABLES):
    """Overlap o_ij = h_i(u) + h_j(-u) + gap - d (mm) of the near pairs, u = (c_j + shift - c_i) / d
    (``_candidate_pairs``; ``cell``: the periodic box's edges, mm, or None; ``tables``: the support
    vertices' hull-climb tables, ``_packing_kernels.support_tables(rel)``, or every vertex tested).

    With ``with_gradient`` also returns do/dc_j (= -do/dc_i), (p, 3): with the maximising vertices
    v_i, v_j of the support functions, o = (v_i - v_j) . u + gap - d, so
    do/dc_j = (I - u u^T)(v_i - v_j) / d - u (a granule's own image, i = j: the two cancel).
    """
    i, j, shift = _candidate_pairs(c, bound, gap, cell)
    o, grad_j = pair_overlaps(np.ascontiguousarray(c, dtype=np.float64), rel, i, j,
                              np.ascontiguousarray(shift, dtype=np.float64), float(gap), bool(with_gradient), *tables)
    if not with_gradient:
        return i, j, o
    return i, j, o, grad_j


def _dot(a, b) -> float:
    """Dot product by NumPy's pairwise summation, not BLAS: bit-reproducible on any thread count."""
    return float(np.sum(a * b))


def _lbfgs(fun, x, max_iter, memory=LBFGS_MEMORY):
    """Minimise ``fun`` (returns value, gradient) by L-BFGS (two-loop recursion, Armijo
    backtracking). Stops at value 0 (no overlap left) or after ``max_iter`` iterations.

    Plain NumPy on purpose: scipy's L-BFGS-B calls BLAS on tiny vectors, whose thread pools make it
    ten times slower on a busy machine and whose summation order can depend on the thread count."""
    e, g = fun(x)
    S, Y = [], []
    for _ in range(int(max_iter)):
        if e == 0.0:
            break
        q = g.copy()
        hist = []
        for s_k, y_k in zip(reversed(S), reversed(Y)):
            rho = 1.0 / _dot(y_k, s_k)
            a = rho * _dot(s_k, q)
            q -= a * y_k
            hist.append((rho, a))
        gamma = _dot(S[-1], Y[-1]) / _dot(Y[-1], Y[-1]) if S else LBFGS_FIRST_SCALE
        r = gamma * q
        for (s_k, y_k), (rho, a) in zip(zip(S, Y), reversed(hist)):
            r += s_k * (a - rho * _dot(y_k, r))
        d = -r
        slope = _dot(g, d)
        if slope >= 0.0:  # not a descent direction: restart from the gradient
            S.clear()
            Y.clear()
            d, slope = -LBFGS_FIRST_SCALE * g, -LBFGS_FIRST_SCALE * _dot(g, g)
        t = 1.0
        while True:
            x_new = x + t * d
            e_new, g_new = fun(x_new)
            if e_new <= e + ARMIJO * t * slope:
                break
            t *= 0.5
            if t < MIN_LINE_STEP:
                return x
        s_k, y_k = x_new - x, g_new - g
        if _dot(s_k, y_k) > 0.0:
            S.append(s_k)
            Y.append(y_k)
            if len(S) > memory:
                S.pop(0)
                Y.pop(0)
        x, e, g = x_new, e_new, g_new
    return x


def _relax(c, rel, bound, lo_ext, hi_ext, box_min, box_max, gap, wall_gap, max_iter, cylinder=False,
           periodic=False, tables=NO_TABLES):
    """Remove overlaps: minimise E = sum max(0, o_ij)^2 over the centres with the walls as bounds
    (``_lbfgs``, walls as penalties), aiming at a slightly larger gap so that the exact check below passes.
    ``cylinder``: the granules also stay inside the cylinder inscribed in the box along z (axis
    through the centre of the x-y face, diameter the x edge): each granule's bounding sphere
    within wall_gap of the cylinder's wall, a penalty of the same form. ``periodic``: no walls,
    the pairs run over the images (``_candidate_pairs``) and the centres come back wrapped into
    the box.

    Returns (centres, success)."""
    cell = (box_max - box_min) if periodic else None
    if periodic:
        lo, hi = np.full(3, -np.inf), np.full(3, np.inf)
    else:
        lo = box_min + wall_gap + lo_ext
        hi = box_max - wall_gap - hi_ext
        if np.any(lo > hi):
            return c, False
    axis_xy = 0.5 * (box_min[:2] + box_max[:2])
    reach = 0.5 * (box_max[0] - box_min[0]) - wall_gap - bound  # largest distance of a centre from the axis
    if cylinder and np.any(reach < 0):
        return c, False
    aim = gap * (1.0 + RELAX_MARGIN) + RELAX_MARGIN_PER_RADIUS * bound.mean()
    n = len(c)

    def energy(x):
        cc = x.reshape(n, 3)
        i, j, o, gj = _pair_overlaps(cc, rel, bound, aim, with_gradient=True, cell=cell, tables=tables)
        pos = o > 0
        i, j, o, gj = i[pos], j[pos], o[pos], gj[pos]
        g = np.zeros((n, 3))
        np.add.at(g, j, 2.0 * o[:, None] * gj)
        np.add.at(g, i, -2.0 * o[:, None] * gj)
        e = float(np.sum(o * o))
        if not periodic:
            below, above = np.minimum(cc - lo, 0.0), np.maximum(cc - hi, 0.0)  # wall violations
            g += 2.0 * (below + above)
            e += float(np.sum(below * below) + np.sum(above * above))
        if cylinder:
            out, radial = _cylinder_violation(cc, axis_xy, reach)
            g[:, :2] += 2.0 * out[:, None] * radial
            e += float(np.sum(out * out))
        return e, g.ravel()

    x = _lbfgs(energy, _inside(np.clip(c, lo, hi), axis_xy, reach, cylinder).ravel(), max_iter)
    c = _inside(np.clip(x.reshape(n, 3), lo, hi), axis_xy, reach, cylinder)
    if periodic:
        c = box_min + np.mod(c - box_min, cell)
    _, _, o = _pair_overlaps(c, rel, bound, gap, cell=cell)  # the check: every vertex tested
    return c, not np.any(o > 0)


def _cylinder_violation(c, axis_xy, reach):
    """(how far each centre lies beyond its reach from the axis (mm, >= 0), unit radial vectors (n, 2))."""
    d = c[:, :2] - axis_xy
    rho = np.linalg.norm(d, axis=1)
    radial = d / np.where(rho > 0, rho, 1.0)[:, None]
    return np.maximum(rho - reach, 0.0), radial


def _inside(c, axis_xy, reach, cylinder):
    """The centres moved radially onto their reach where they lie beyond it (no-op without a cylinder)."""
    if not cylinder:
        return c
    out, radial = _cylinder_violation(c, axis_xy, reach)
    c = c.copy()
    c[:, :2] -= out[:, None] * radial
    return c


def _check_packing_inputs(n, radius_spread, target_density, wall_gap, particle_gap) -> None:
    if n < 1:
        raise InputError("n", f"need at least one particle, got {n}")
    if not 0 <= radius_spread < 1.0 / RADIUS_TRUNCATION:
        raise InputError("radius_spread", f"{radius_spread} outside [0, {1 / RADIUS_TRUNCATION})")
    if not 0 < target_density < 0.75:
        raise InputError("target_density", f"{target_density} is not a packing density in (0, 0.75)")
    if wall_gap < 0 or particle_gap < 0:
        raise InputError("gap", "wall_gap and particle_gap must be >= 0 mm")


def _target_box(box, aspect, solid, target_density, n) -> np.ndarray:
    """Final edge lengths (mm): the given box, or the box of edge ratios ``aspect`` at ``target_density``."""
    if box is None:
        return aspect * np.cbrt(solid / target_density)
    target = np.asarray(box, dtype=np.float64)
    if target.shape != (3,) or np.any(target <= 0):
        raise InputError("box", f"box must be three positive edge lengths (mm), got {box}")
    if solid / target.prod() >= 0.75:
        raise InputError("box", f"{n} granules need {solid:.3g} mm^3, {solid / target.prod():.0%} "
                         "of the box; no random packing is that dense", "use a larger box or fewer particles")
    return target


def _compress(c, start, target, fixed_box, solid, target_density, max_aspect, relax):
    """(centres, edges, jammed): shrink the box from ``start`` towards ``target``, relaxing the
    overlaps after each step (``relax(centres, edges) -> (centres, ok)``). Isotropic steps first,
    then one axis at a time (the box edges adapt to the arrangement, within ``max_aspect`` of
    each other): each axis keeps its own step, halved when it fails."""
    edges, jammed = start.copy(), False
    steps = np.full(3, FIRST_STEP)
    while np.any(edges > target):
        progressed = False
        for axes in ([0, 1, 2], [0], [1], [2]) if not fixed_box else ([0, 1, 2],):
            if np.all(steps[axes] < MIN_STEP):
                continue
            trial = edges.copy()
            trial[axes] = np.maximum(edges[axes] * (1.0 - steps[axes]), target[axes] if fixed_box else 0)
            if not fixed_box and trial.max() / trial.min() > max_aspect:
                steps[axes] *= 0.5
                continue
            moved = c * (trial / edges)
            moved, ok = relax(moved, trial)
            if ok:
                c, edges, progressed = moved, trial, True
                if not fixed_box and solid / edges.prod() >= target_density:
                    break
            else:
                steps[axes] *= 0.5
        if not fixed_box and solid / edges.prod() >= target_density:
            break
        if not progressed and np.all(steps < MIN_STEP):
            jammed = True
            break
    return c, edges, jammed


def random_packing(n: int, *, radius: float = DEFAULT_RADIUS, radius_spread: float = DEFAULT_RADIUS_SPREAD,
                   roughness: float = DEFAULT_ROUGHNESS, box=None,
                   target_density: float | None = None, wall_gap: float = DEFAULT_WALL_GAP,
                   particle_gap: float = DEFAULT_PARTICLE_GAP, subdivisions: int = DEFAULT_SUBDIVISIONS,
                   aspect=(1.0, 1.0, 1.0), max_aspect: float = DEFAULT_MAX_ASPECT,
                   seed: int = 0, psd: str | None = None, cylinder=None, periodic: bool = False) -> GeneratedPacking:
    """A dense random packing of ``n`` granules (see the module docstring).

    ``radius`` mean radius (mm), ``radius_spread`` relative standard deviation, ``roughness``
    relative RMS deviation from a sphere. ``box`` (3 edge lengths, mm) fixes the final box
    (``InputError`` if the granules jam before it is reached); otherwise the box, of edge ratios
    ``aspect``, is compressed to ``target_density`` or until it jams. The box has its lower corner at
    the origin. The same ``seed`` gives the same packing. ``psd``: a particle size distribution
    (``lognormal:MEAN,SD`` or a CSV of radii, ``mpfem.mesh.psd``) instead of ``radius`` and
    ``radius_spread``. ``cylinder`` = (D, H) mm fills a cylinder of diameter D and height H along
    z instead of a box (a die; the box is the cylinder's bounding box D x D x H, and ``cylinder``
    records the diameter, height and axis); the relative density is then over the cylinder's
    volume pi D^2 H / 4. ``periodic``: the box is a periodic cell (module docstring; no walls,
    ``wall_gap`` unused); ``InputError`` if the granules jam before ``target_density`` or are too
    large for the box. ``target_density`` default: DEFAULT_TARGET_DENSITY (a box in walls, a
    ceiling), DEFAULT_PERIODIC_DENSITY (a periodic box, reached).
    """
    n = int(n)
    if target_density is None:
        target_density = DEFAULT_PERIODIC_DENSITY if periodic else DEFAULT_TARGET_DENSITY
    _check_packing_inputs(n, radius_spread, target_density, wall_gap, particle_gap)
    if periodic and cylinder is not None:
        raise InputError("cylinder", "a die (cylinder) has walls; it cannot be periodic", "leave out --periodic")
    if cylinder is not None:
        if box is not None:
            raise InputError("cylinder", "give a box or a cylinder, not both")
        if len(cylinder) != 2 or not all(np.isfinite(v) and v > 0 for v in cylinder):
            raise InputError("cylinder", f"needs a positive diameter and height (mm), got {cylinder}")
        box = (cylinder[0], cylinder[0], cylinder[1])
    rng = np.random.default_rng(seed)
    if psd is not None:
        from mpfem.mesh.psd import sample_radii

        radii = sample_radii(psd, n, rng, RADIUS_TRUNCATION)
    else:
        z = np.clip(rng.normal(size=n), -RADIUS_TRUNCATION, RADIUS_TRUNCATION)
        radii = radius * (1.0 + radius_spread * z)
    granules = [random_granule(rng, r, roughness) for r in radii]
    surfaces0 = [g.surface(subdivisions) for g in granules]  # centred at the origin
    rel = np.stack([v for v, _ in surfaces0])                 # (n, nv, 3), relative to the centre
    faces = surfaces0[0][1]
    volumes = np.array([_volume(v, faces) for v in rel])
    bound = np.linalg.norm(rel, axis=2).max(axis=1)
    lo_ext, hi_ext = -rel.min(axis=1), rel.max(axis=1)
    aspect = np.asarray(aspect, dtype=np.float64)
    aspect = aspect / np.cbrt(aspect.prod())
    solid = volumes.sum()
    target = _target_box(box, aspect, solid, target_density, n)
    if periodic:
        v, f = surfaces0[0]
        edge = float(np.linalg.norm(v[f[:, [1, 2, 0]]] - v[f], axis=2).mean())
        min_edge = float((lo_ext + hi_ext).max()) + PERIODIC_EDGE_MARGIN_EDGES * edge  # the cell's limit
        _check_periodic_box(target, min_edge, n, box is not None, target_density)
    if cylinder is None:
        start = np.maximum(target, aspect * np.cbrt(solid / START_DENSITY))
        start = np.maximum(start, 2.0 * (bound.max() + wall_gap) * (1.0 + START_BOX_MARGIN))
    else:  # a cylinder grows about its shape: the start is the target scaled to START_DENSITY
        if solid / (target.prod() * CYLINDER_IN_BOX) >= MAX_CYLINDER_DENSITY:
            raise InputError("cylinder", f"{n} granules need {solid:.3g} mm^3, "
                             f"{solid / (target.prod() * CYLINDER_IN_BOX):.0%} of the cylinder; no random packing "
                             "is that dense", "use a larger cylinder or fewer particles")
        scale = max(1.0, float(np.cbrt(solid / (START_DENSITY * CYLINDER_IN_BOX * target.prod()))),
                    2.0 * (bound.max() + wall_gap) * (1.0 + START_BOX_MARGIN) / float(target.min()))
        start = target * scale
    box_min = np.zeros(3)
    c = _rsa(rng, start, bound, lo_ext, hi_ext, wall_gap, particle_gap, cylinder is not None, periodic)
    tables = support_tables(rel)  # the support vertices by a climb over each granule's hull

    def relax(moved, trial):
        if periodic and np.any(trial < min_edge):
            return moved, False
        return _relax(moved, rel, bound, lo_ext, hi_ext, box_min, trial, particle_gap, wall_gap,
                      MAX_RELAX_ITERATIONS, cylinder is not None, periodic, tables)

    c, edges, jammed = _compress(c, start, target, box is not None, solid, target_density, max_aspect, relax)
    if periodic and box is None and jammed:
        raise InputError("density", f"the {n} granules jam at relative density {solid / edges.prod():.3f} "
                         f"in a periodic box of {np.round(edges, 3).tolist()} mm, before the requested "
                         f"{target_density:g}", f"ask for at most {solid / edges.prod():.2f}, or another seed")
    if box is not None and np.any(edges > target * (1 + 1e-12)):
        raise InputError("box" if cylinder is None else "cylinder",
                         f"the {n} granules jam at relative density {solid / edges.prod():.3f} "
                         f"in a box of {np.round(edges, 3).tolist()} mm, before reaching {target.tolist()} mm",
                         "use a larger box, fewer or smaller particles")
    surfaces = [(c[k] + rel[k], faces.copy()) for k in range(n)]
    granules = [g.moved(c[k]) for k, g in enumerate(granules)]
    params = dict(n=n, radius=radius, radius_spread=radius_spread, roughness=roughness,
                  target_density=target_density, wall_gap=wall_gap, particle_gap=particle_gap,
                  subdivisions=subdivisions, seed=seed, **({"psd": psd} if psd is not None else {}),
                  **({"periodic": True} if periodic else {}))
    record = None
    if cylinder is not None:
        params["cylinder"] = [float(v) for v in cylinder]
        record = {"diameter": float(edges[0]), "height": float(edges[2]), "axis": 2,
                  "centre": [float(0.5 * edges[0]), float(0.5 * edges[1])]}
    volume = edges.prod() * (CYLINDER_IN_BOX if cylinder is not None else 1.0)
    return GeneratedPacking(granules, surfaces, box_min, box_min + edges, volumes,
                            float(solid / volume), jammed, params, record, periodic)


def _check_periodic_box(target, min_edge, n, fixed, target_density) -> None:
    """InputError unless the box's smallest edge (mm) holds the largest granule (``min_edge``)."""
    if target.min() < min_edge:
        what = "the box" if fixed else f"relative density {target_density:g}"
        raise InputError("box" if fixed else "density",
                         f"{what} needs a periodic box of {np.round(target, 3).tolist()} mm for {n} granules, "
                         f"smaller than the largest granule plus the cell's margin ({min_edge:.3g} mm): it would "
                         "touch its own image", "use a larger box or more particles" if fixed else
                         "use more particles or a lower density")


def _volume(v, f):
    t = v[f]
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)


def _rsa(rng, edges, bound, lo_ext, hi_ext, wall_gap, gap, cylinder=False, periodic=False):
    """Random sequential addition by bounding spheres (dilute start), largest granule first;
    ``cylinder``: inside the cylinder inscribed in the box along z; ``periodic``: anywhere in
    the box, the distances to the nearest images (minimum image: the nearest image is apart,
    so all are)."""
    order = np.argsort(-bound)
    c = np.zeros((len(bound), 3))
    placed_c, placed_bound = np.zeros((len(bound), 3)), np.zeros(len(bound))  # the first m placed, in order
    for m, k in enumerate(order):
        if periodic:
            lo, hi = np.zeros(3), edges
        else:
            lo, hi = wall_gap + lo_ext[k], edges - wall_gap - hi_ext[k]
        reach = bound[k] + placed_bound[:m] + gap
        for _ in range(RSA_ATTEMPTS):
            x = lo + rng.random(3) * (hi - lo)
            off_axis = math.hypot(x[0] - 0.5 * edges[0], x[1] - 0.5 * edges[1])
            if cylinder and off_axis > 0.5 * edges[0] - wall_gap - bound[k]:
                continue
            d = x - placed_c[:m]
            if periodic:
                d -= edges * np.round(d / edges)
            if np.all(np.linalg.norm(d, axis=1) >= reach):
                break
        else:
            raise InputError("n", f"could not place {len(bound)} granules at the start density",
                             "this is a bug for densities below 0.3; report it")
        c[k] = placed_c[m] = x
        placed_bound[m] = bound[k]
    return c


def overlaps(packing: GeneratedPacking) -> np.ndarray:
    """The separating-plane overlaps o_ij (mm, <= -particle_gap when apart) of all near pairs
    (of a periodic packing: over the images too)."""
    c = np.array([g.center for g in packing.granules])
    rel = np.stack([v - c[k] for k, (v, _) in enumerate(packing.surfaces)])
    bound = np.linalg.norm(rel, axis=2).max(axis=1)
    cell = packing.box_max - packing.box_min if packing.periodic else None
    return _pair_overlaps(c, rel, bound, 0.0, cell=cell)[2]


def mesh_packing(generated: GeneratedPacking, size: float | None = None, *, workers: int | None = None,
                 source: str = "", mesh: str = DEFAULT_PACKING_MESH):
    """Tet-mesh every granule of ``generated`` (surface triangles kept, so non-overlap carries
    over exactly) and return a ``Packing`` (see ``mpfem.mesh.packing_io``) and the meshed particles.

    ``size`` (mm) caps the interior element size; default: the mean surface edge length.
    ``mesh``: "template" (default) maps a few gmsh meshes of the unit icosphere onto the granules
    (``template_meshes``: one gmsh call per size class instead of one per granule); "each"
    meshes every granule with gmsh on its own (``workers`` processes).
    """
    from mpfem.mesh.meshing import mesh_surfaces
    from mpfem.mesh.packing_io import Packing, Particle

    if mesh not in PACKING_MESHES:
        raise InputError("mesh", f"unknown packing mesh {mesh!r}", f"use one of {', '.join(PACKING_MESHES)}")
    if size is None:
        v, f = generated.surfaces[0]
        e = v[f[:, [1, 2, 0]]] - v[f]
        size = float(np.linalg.norm(e, axis=2).mean())
    if mesh == "template":
        meshed = template_meshes(generated, size)
    else:
        meshed = mesh_surfaces(generated.surfaces, size, remesh=False, workers=workers)
    particles = [Particle.from_mesh(k, m.mesh, surface=generated.surfaces[k]) for k, m in enumerate(meshed)]
    if not source:
        source = "mpfem.mesh.packing.random_packing(" + ", ".join(f"{k}={v!r}" for k, v in generated.params.items()) + ")"
        if mesh == "template":
            source += "; meshed from unit-icosphere templates (mesh_packing(mesh='template'))"
    return (Packing(generated.box_min, generated.box_max, particles, None, source, generated.cylinder,
                    generated.periodic), meshed)


def template_meshes(generated: GeneratedPacking, size: float) -> list:
    """Every granule's tet mesh mapped from a gmsh mesh of the unit icosphere (``MeshedParticle``s).

    Each granule's surface is the unit icosphere u mapped to c + u r(u) (``Granule.surface``),
    the same triangles for all. The unit icosphere is meshed once per size class (the relative
    size ``size`` / R of the granules of radius R in a geometric bin of ratio
    ``TEMPLATE_SIZE_RATIO``, meshed at the bin's geometric mean), and a template node p goes to

        x = c + p r(p / |p|)          (the star-shaped map of the unit ball onto the granule),

    its surface nodes exactly to the granule's surface vertices (the triangles that were checked
    for overlaps, node for node, as with ``mesh="each"``). The map is smooth away from the centre
    and close to the scaling by R for a few per cent of roughness, so the elements keep most of
    gmsh's quality (16 granules: mean radius ratio 0.825 against 0.835 meshed one by one; the worst
    of 10,000 granules 0.26); a granule whose mapped mesh would have an inverted or degenerate
    element is meshed by gmsh on its own instead."""
    from scipy.spatial import cKDTree

    from mpfem.mesh.core import TetMesh
    from mpfem.mesh.granule import icosphere
    from mpfem.mesh.meshing import MeshedParticle, mesh_surface, surface_volume
    from mpfem.mesh.quality import quality_report

    u, faces = icosphere(int(generated.params.get("subdivisions", DEFAULT_SUBDIVISIONS)))
    if any(f.shape != faces.shape or not np.array_equal(f, faces) for _, f in generated.surfaces):
        raise InputError("mesh", "template meshing needs the generator's icosphere surfaces",
                         "mesh the packing with mesh='each'")
    radii = np.array([g.radius for g in generated.granules])
    classes = np.floor(np.log(size / radii) / np.log(TEMPLATE_SIZE_RATIO)).astype(np.int64)
    templates = {}
    for k in np.unique(classes):
        rel_size = TEMPLATE_SIZE_RATIO ** (k + 0.5)
        unit = mesh_surface(u, faces, rel_size, remesh=False, field="unit icosphere template").mesh
        dist, vertex = cKDTree(u).query(unit.points)
        on_surface = dist <= TEMPLATE_MATCH_TOLERANCE
        if np.count_nonzero(on_surface) != len(u):
            raise RuntimeError("the template mesh does not keep the icosphere's vertices")  # gmsh keeps them
        templates[k] = (unit, on_surface, vertex[on_surface])
    out = []
    for idx, (g, (verts, _)) in enumerate(zip(generated.granules, generated.surfaces)):
        unit, on_surface, vertex = templates[classes[idx]]
        p = unit.points
        rho = np.linalg.norm(p, axis=1)
        direction = p / np.where(rho > 0, rho, 1.0)[:, None]
        points = g.center + p * g.radius_at(direction)[:, None]
        points[on_surface] = verts[vertex]
        try:
            m = TetMesh(points, unit.tets.copy()).checked(f"particle {idx}")
        except InputError:  # a mapped tet inverted or degenerate: gmsh on this granule alone
            out.append(mesh_surface(verts, faces, size, remesh=False, field=f"particle {idx}"))
            continue
        out.append(MeshedParticle(mesh=m, quality=quality_report(m), faces=int(len(faces)),
                                  surface_volume=surface_volume(verts, faces)))
    return out


#: Volume fractions of --material-fraction must sum to 1 within this (round-off of decimals
#: such as 0.1 + 0.2 + 0.7).
FRACTION_SUM_TOLERANCE = 1e-6
#: Characters of a material label: those of a TOML bare key, so that ``[material.LABEL]`` works.
LABEL_CHARACTERS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-")


def parse_material_fractions(text: str) -> dict[str, float]:
    """``NAME=F,NAME=F`` -> {NAME: F}: volume fractions in (0, 1] summing to 1, names unique
    and made of letters, digits, ``_`` and ``-`` (TOML bare keys)."""
    where, fix = "--material-fraction", "e.g. --material-fraction binder=0.3,api=0.7"
    fractions: dict[str, float] = {}
    for item in text.split(","):
        name, sep, value = item.strip().partition("=")
        name = name.strip()
        if not sep or not name or not set(name) <= LABEL_CHARACTERS:
            raise InputError(where, f"{item.strip()!r} is not NAME=F with NAME of letters, digits, _ or -", fix)
        if name in fractions:
            raise InputError(where, f"material {name!r} is given twice", fix)
        try:
            f = float(value)
        except ValueError:
            raise InputError(where, f"{item.strip()!r}: {value!r} is not a number", fix) from None
        if not 0.0 < f <= 1.0:
            raise InputError(where, f"{name}: fraction {f} must lie in (0, 1]", fix)
        fractions[name] = f
    total = sum(fractions.values())
    if abs(total - 1.0) > FRACTION_SUM_TOLERANCE:
        raise InputError(where, f"the volume fractions sum to {total:g}, not 1", fix)
    return fractions


def draw_materials(volumes, fractions: dict[str, float], seed: int = 0) -> list[str]:
    """A material label per particle such that each material's share of the solid volume is as
    close to its fraction as the particle volumes allow.

    Rule: the particles are visited in a random order (``numpy.random.default_rng(seed)``
    permutation; the same seed gives the same labels) and each goes to the material whose deficit
    (target volume F V minus the volume it has so far) is largest, ties to the first named. A
    material only receives a particle while its deficit is the largest, hence >= 0, so it ends at
    most one particle's volume above its target; the deficits sum to zero at the end, so with two
    materials each lies within the largest particle volume of its target (k materials: within
    k - 1 of them below). Raises ``InputError`` if a material draws no particle at all."""
    volumes = np.asarray(volumes, dtype=np.float64)
    names = list(fractions)
    target = np.array([fractions[n] for n in names]) * float(volumes.sum())
    assigned = np.zeros(len(names))
    labels: list[str] = [""] * volumes.size
    for k in np.random.default_rng(seed).permutation(volumes.size):
        m = int(np.argmax(target - assigned))
        assigned[m] += volumes[k]
        labels[k] = names[m]
    for m, name in enumerate(names):
        if assigned[m] == 0.0:
            raise InputError("--material-fraction", f"no particle drew material {name!r}: its fraction "
                             f"{fractions[name]:g} is below one particle's share of {volumes.size}",
                             "use more particles (--n) or a larger fraction")
    return labels


def assign_materials(packing, fractions: dict[str, float], seed: int = 0):
    """Label the particles of ``packing`` (a ``mpfem.mesh.packing_io.Packing``, in place) with
    ``draw_materials`` of their volumes; returns it, its ``source`` noting the draw."""
    labels = draw_materials([p.volume for p in packing.particles], fractions, seed)
    for p, label in zip(packing.particles, labels):
        p.material = label
    spec = ",".join(f"{k}={v:g}" for k, v in fractions.items())
    packing.source = f"{packing.source}; materials drawn by volume fraction {spec} (seed {seed})".lstrip("; ")
    return packing
