"""The static Model (built once) and the time-varying State of an explicit run.

Model: connectivity, reference geometry, lumped (scaled) masses, material parameter tables,
the node -> element CSR table of the deterministic gather, and the surface (built lazily, only
when a wall or contact term asks for it). State: positions, half-step velocities, forces,
material state variables, energy accumulators, time.

Parts are stored contiguously (nodes and elements), grouped by (material model, element
formulation) so that one kernel call covers every part of a group. With ``renumber`` (the
default; scene ``solver.renumber``, docs/performance.md), within each part nodes are
renumbered in reverse Cuthill-McKee order of the node graph and elements sorted by their
renumbered nodes (``locality_order``): gmsh numbers nodes in no useful order, and an element's
four nodes far apart in memory cost up to 2x in the kernels (docs/performance.md).
``Model.numbering`` (``node_user`` / ``elem_user``) give each internal node / element its place in the user's
numbering (the parts' own meshes, concatenated in model part order): output (field files,
messages) is written in that numbering.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mpfem.errors import InputError
from mpfem.material.base import J2, Elastic
from mpfem.mesh.core import TetMesh, boundary_faces, shortest_altitudes
from mpfem.solver.increment import new_estimate

#: Element formulations: the plain constant-strain tet and the averaged-nodal-pressure tet.
ELEMENTS = ("tet4", "tet4-anp")

#: Integer type of the index tables the element kernels read every step (connectivity, the
#: node -> element CSR table, each element's material): int32 halves their memory traffic against
#: int64 (docs/performance.md, "Element kernel and int32 tables"). It bounds a model to
#: 2**31 - 1 CSR entries (4 per element: 536 M elements) and as many nodes, far beyond what fits
#: in memory here (a 10,000-particle packing is ~7 M elements, and each element needs ~0.5 kB of
#: state); ``build_model`` refuses a larger model.
INDEX = np.int32
#: The largest count an ``INDEX`` table can hold.
INDEX_MAX = int(np.iinfo(INDEX).max)


@dataclass(slots=True)
class PartInput:
    """What the model builder needs for one part (the scene produces these)."""

    name: str
    mesh: TetMesh
    material: Elastic | J2
    element: str = "tet4-anp"
    velocity: tuple = (0.0, 0.0, 0.0)
    #: mass scaling of this part: None, {"factor": f} or {"target_dt": s}
    mass_scaling: dict | None = None


@dataclass(slots=True)
class Part:
    """A part's place in the model arrays: nodes [node_start, node_stop), elements likewise."""

    name: str
    material: Elastic | J2
    element: str
    node_start: int
    node_stop: int
    elem_start: int
    elem_stop: int
    added_mass: float = 0.0
    mass: float = 0.0


@dataclass(slots=True)
class ElementGroup:
    """Elements [elem_start, elem_stop) and nodes [node_start, node_stop) sharing one kernel."""

    model: str  # "elastic" | "j2"
    element: str  # "tet4" | "tet4-anp"
    elem_start: int
    elem_stop: int
    node_start: int
    node_stop: int

    @property
    def nodal_pressure(self) -> bool:
        return self.element == "tet4-anp"

    @property
    def n_elements(self) -> int:
        return self.elem_stop - self.elem_start


@dataclass(slots=True)
class Geometry:
    """Reference geometry: n nodes, m tets.

    X (n, 3) reference positions, mm; tets (m, 4) int64 connectivity; volume0 (m,) reference
    volumes, mm^3; dref_inv (m, 9) inverse reference edge matrices (when any part is elastic),
    else (0, 9), 1/mm.
    """

    X: np.ndarray
    tets: np.ndarray
    volume0: np.ndarray
    dref_inv: np.ndarray


@dataclass(slots=True)
class Masses:
    """Lumped masses and densities, after mass scaling.

    elem_rho (m,) element density after scaling, t/mm^3; mass (n,) lumped mass after scaling, t;
    mass_unscaled (n,) lumped mass of the materials' own densities, t; inv_mass (n,) 1 / mass,
    1/t; target_dt the largest mass-scaling target increment of any part (s), or None.
    """

    elem_rho: np.ndarray
    mass: np.ndarray
    mass_unscaled: np.ndarray
    inv_mass: np.ndarray
    target_dt: float | None = None


@dataclass(slots=True)
class MaterialTables:
    """Material parameters as arrays the kernels read: M materials, R the most hardening rows.

    materials: the M parameter objects (Elastic | J2); elem_mat (m,) int32 material of each
    element; mat_K (M,) bulk and mat_mu (M,) shear moduli, MPa; hard_eps (M, R) equivalent
    plastic strains and hard_sig (M, R) yield stresses (MPa) of the hardening tables (J2; zero
    rows otherwise); hard_slope (M, R) the segment slopes (MPa; ``hardening_slopes``: row j < n - 1
    the slope from row j to j + 1, row n - 1 the slope past the last row); hard_n (M,) rows used.
    """

    materials: list
    elem_mat: np.ndarray
    mat_K: np.ndarray
    mat_mu: np.ndarray
    hard_eps: np.ndarray
    hard_sig: np.ndarray
    hard_slope: np.ndarray
    hard_n: np.ndarray


@dataclass(slots=True)
class Topology:
    """Node-element and part tables.

    elem_part (m,) / node_part (n,) int64 part index of each element / node; node_ptr (n+1,),
    node_elems (nnz,), node_slots (nnz,), all int32 (``INDEX``): the CSR node -> element table of
    the deterministic gather (elements around node a are node_elems[node_ptr[a]:node_ptr[a+1]], in
    ascending order; node_slots the same entries as 4 e + local, local the node's place 0..3 in
    element e: the row of the (4 m, 3) element forces); node_volume0 (n,) sum of V0 of the
    elements around each node, mm^3; node_K (n,) bulk modulus of the node's part, MPa.
    """

    elem_part: np.ndarray
    node_part: np.ndarray
    node_ptr: np.ndarray
    node_elems: np.ndarray
    node_slots: np.ndarray
    node_volume0: np.ndarray
    node_K: np.ndarray


@dataclass(slots=True)
class Numbering:
    """The user's numbering: node_user (n,) / elem_user (m,) user index of each internal node /
    element (the parts' meshes concatenated in model part order); both None when the model was
    built without renumbering (internal = user)."""

    node_user: np.ndarray | None = None
    elem_user: np.ndarray | None = None


@dataclass(slots=True)
class Surface:
    """The boundary of all parts: triangles (k, 3) int64 outward oriented, sorted by part;
    owner (k,) element of each; part (k,) part index of each; nodes (s,) sorted unique nodes."""

    triangles: np.ndarray
    owner: np.ndarray
    part: np.ndarray
    nodes: np.ndarray


@dataclass(slots=True)
class Model:
    """Static arrays of a run, grouped (see each group's docstring for shapes and units)."""

    parts: list[Part]
    groups: list[ElementGroup]
    geometry: Geometry
    masses: Masses
    tables: MaterialTables
    topology: Topology
    initial_velocity: np.ndarray  # (n, 3) mm/s
    bulk_viscosity: tuple[float, float]
    numbering: Numbering = field(default_factory=Numbering)
    _surface: Surface | None = field(default=None, repr=False)

    @property
    def n_nodes(self) -> int:
        return int(self.geometry.X.shape[0])

    @property
    def n_elements(self) -> int:
        return int(self.geometry.tets.shape[0])

    @property
    def added_mass_fraction(self) -> float:
        m0 = float(self.masses.mass_unscaled.sum())
        return float(self.masses.mass.sum()) / m0 - 1.0

    def part_index(self, name: str) -> int:
        for i, p in enumerate(self.parts):
            if p.name == name:
                return i
        raise InputError("part", f"no part named {name!r}", f"parts are {[p.name for p in self.parts]}")

    # -- surface, built the first time a wall or contact term needs it -------------------------
    def _built_surface(self) -> Surface:
        if self._surface is None:
            # int64 like the contact and wall tables it feeds (their kernels' one signature)
            tris, owner = boundary_faces(self.geometry.tets.astype(np.int64))
            # by part, then in the user's element order (np.lexsort is stable: an element's faces
            # keep their local order): the contact's facet order, hence its choice between equally
            # close facets (a node over a shared edge), is the same renumbered or not
            elem_user, elem_part = self.numbering.elem_user, self.topology.elem_part
            user = owner if elem_user is None else elem_user[owner]
            order = np.lexsort((user, elem_part[owner]))
            tris, owner = np.ascontiguousarray(tris[order]), np.ascontiguousarray(owner[order])
            self._surface = Surface(tris, owner, elem_part[owner], np.unique(tris))
        return self._surface

    # one read-only property per surface array (the public way in; the Surface is built lazily)
    @property
    def surface_triangles(self) -> np.ndarray:
        """(k, 3) int64 outward-oriented boundary triangles of all parts, sorted by part."""
        return self._built_surface().triangles

    @property
    def surface_owner(self) -> np.ndarray:
        """(k,) element each surface triangle belongs to."""
        return self._built_surface().owner

    @property
    def surface_part(self) -> np.ndarray:
        """(k,) part index of each surface triangle."""
        return self._built_surface().part

    @property
    def surface_nodes(self) -> np.ndarray:
        """(s,) sorted unique node indices on the surface."""
        return self._built_surface().nodes

    def bulk_modulus_of_elements(self, elems: np.ndarray) -> np.ndarray:
        return self.tables.mat_K[self.tables.elem_mat[elems]]

    def node_stable_increments(self) -> np.ndarray:
        """(n,) smallest reference element increment around each node (s)."""
        dt_e = self.element_stable_increments()
        out = np.full(self.n_nodes, np.inf)
        np.minimum.at(out, self.geometry.tets.ravel(), np.repeat(dt_e, 4))
        return out

    def penalty_stable_increment(self, nodes: np.ndarray, k: np.ndarray) -> float:
        """Stable increment (s) of surface nodes carrying penalty springs k (N/mm).

        A node a with its elements and a spring oscillates at omega_a^2 = (2 / dt_a)^2 + k_a / m_a
        (Gershgorin: the spring adds k_a to the node's row of the stiffness), dt_a the smallest
        element increment around it; the increment is min_a 2 / omega_a. The solver takes the
        smaller of this and the current element limit.
        """
        if nodes.size == 0:
            return math.inf
        dt_a = self.node_stable_increments()[nodes]
        omega2 = (2.0 / dt_a) ** 2 + k / self.masses.mass[nodes]
        return float(2.0 / np.sqrt(omega2.max()))

    def user_node_order(self) -> np.ndarray:
        """(n,) internal index of each user node: ``a[model.user_node_order()]`` is a per-node
        array ``a`` in the user's numbering (identity without renumbering)."""
        node_user = self.numbering.node_user
        return np.arange(self.n_nodes) if node_user is None else np.argsort(node_user)

    def user_element_order(self) -> np.ndarray:
        """(m,) internal index of each user element (``user_node_order`` for elements)."""
        elem_user = self.numbering.elem_user
        return np.arange(self.n_elements) if elem_user is None else np.argsort(elem_user)

    def user_tets(self) -> np.ndarray:
        """(m, 4) the connectivity in the user's node and element numbering."""
        if self.numbering.node_user is None:
            return self.geometry.tets.astype(np.int64)
        return self.numbering.node_user[self.geometry.tets][self.user_element_order()]

    def user_element(self, e: int) -> int:
        """The user (global) index of internal element ``e``."""
        elem_user = self.numbering.elem_user
        return int(e) if elem_user is None else int(elem_user[e])

    def element_stable_increments(self) -> np.ndarray:
        """Stable increment of each element in the reference configuration at rest (s), with
        the mass-scaled density and the linear bulk viscosity: L / c_d (sqrt(1 + b1^2) - b1)."""
        g, t = self.geometry, self.tables
        return reference_increments(g.X, g.tets, g.volume0, self.masses.elem_rho,
                                    t.mat_K[t.elem_mat], t.mat_mu[t.elem_mat], self.bulk_viscosity[0])


@dataclass(slots=True)
class State:
    """Time-varying arrays of a run (see the module docstring)."""

    x: np.ndarray  # (n, 3) positions at t, mm
    v: np.ndarray  # (n, 3) velocities at t - dt/2, mm/s
    fint: np.ndarray  # (n, 3) internal forces at x, N
    force: np.ndarray  # (n, 3) total force (external - internal) at x, N
    fe: np.ndarray  # (m, 4, 3) element force buffer
    elem_dt: np.ndarray  # (m,) element stable increments at x
    w_int: np.ndarray  # (n,) cumulative internal work per node, mJ
    w_visc: np.ndarray  # (m,) cumulative bulk-viscosity dissipation per element, mJ
    vol_cur: np.ndarray  # (m,) current volumes (tet4-anp groups), or (0,)
    pressure: np.ndarray  # (n,) nodal pressures (tet4-anp groups), or (0,)
    statevars: list  # per element group: (m_group, n_state) or None
    t: float = 0.0
    step: int = 0
    dt: float = 0.0  # last increment used (x(t) = x(t - dt) + dt v)
    #: global stable-increment estimator (solver/increment.py): [2 / sqrt(lambda_est) s, element
    #: bound at that estimate s, its step, number of estimates], and the Ritz vector (n, 3)
    estimate: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ritz: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


def reference_increments(X, tets, volume0, rho, K, mu, b1) -> np.ndarray:
    """Element stable increments L / c_d (sqrt(1 + b1^2) - b1), L the shortest altitude 3V/A_max."""
    L = shortest_altitudes(X, tets, volume0)
    cd = np.sqrt((K + 4.0 / 3.0 * mu) / rho)
    return L / cd * (math.sqrt(1.0 + b1 * b1) - b1)


def build_model(parts: list[PartInput], bulk_viscosity=(0.06, 1.2), mass_scaling: dict | None = None,
                dt_safety: float = 0.9, renumber: bool = True) -> Model:
    """Assemble the model arrays from parts.

    Mass scaling (per part, or ``mass_scaling`` for all parts without their own):
    ``{"factor": f}`` multiplies the density by f; ``{"target_dt": dt}`` scales the density of
    every element whose increment dt_safety * dt_e is below dt by (dt / (dt_safety dt_e))^2, so
    the run's increment is dt (the semi-automatic scaling of the thesis, done once at the start).
    ``renumber``: nodes and elements of each part in ``locality_order`` (module docstring).
    """
    order = _kernel_order(parts)
    X, tets, model_parts, numbering = _concatenate_parts(parts, order, renumber)
    groups = _element_groups(model_parts)
    tables = _material_tables(parts, order, model_parts, tets.shape[0])
    elem_part, node_part, initial_velocity = _part_maps(parts, order, model_parts, X.shape[0], tets.shape[0])
    geometry = _reference_geometry(X, tets, any(g.model == "elastic" for g in groups))
    b1, b2 = (float(b) for b in bulk_viscosity)
    if b1 < 0 or b2 < 0:
        raise InputError("solver.bulk_viscosity", "coefficients must be non-negative", "Abaqus default: [0.06, 1.2]")
    masses = _scaled_masses(parts, order, model_parts, geometry, tables, b1, mass_scaling, dt_safety)
    topology = _node_topology(geometry, tables, elem_part, node_part)
    return Model(parts=model_parts, groups=groups, geometry=geometry, masses=masses, tables=tables,
                 topology=topology, initial_velocity=initial_velocity, bulk_viscosity=(b1, b2), numbering=numbering)


def _kernel_order(parts: list[PartInput]) -> list[int]:
    """The parts' indices in model order: grouped by (material model, element formulation), so
    that one kernel call covers every part of a group (stable: input order within a group)."""
    if not parts:
        raise InputError("part", "the scene has no parts", "add at least one [[part]]")
    key = {("elastic", "tet4"): 0, ("elastic", "tet4-anp"): 1, ("j2", "tet4"): 2, ("j2", "tet4-anp"): 3}
    for p in parts:
        if p.element not in ELEMENTS:
            raise InputError(f"part.{p.name}.element", f"unknown element {p.element!r}", f"use one of {ELEMENTS}")
    return sorted(range(len(parts)), key=lambda i: key[(parts[i].material.model, parts[i].element)])


def _concatenate_parts(parts: list[PartInput], order: list[int], renumber: bool):
    """(X (n, 3), tets (m, 4), the model's Parts, Numbering): the checked meshes of the parts in
    model order, each part's nodes and elements in ``locality_order`` when ``renumber``."""
    X_blocks, T_blocks, model_parts = [], [], []
    node_user_blocks, elem_user_blocks = [], []
    n_off = e_off = 0
    for i in order:
        p = parts[i]
        mesh = p.mesh.checked(f"part.{p.name}.mesh")
        points, tets_local = mesh.points, mesh.tets
        if renumber:
            node_new, elem_order = locality_order(tets_local, mesh.n_nodes)
            node_old = np.empty_like(node_new)
            node_old[node_new] = np.arange(node_new.size)
            points = points[node_old]
            tets_local = node_new[tets_local[elem_order]]
            node_user_blocks.append(node_old + n_off)
            elem_user_blocks.append(elem_order + e_off)
        X_blocks.append(points)
        T_blocks.append(tets_local + n_off)
        model_parts.append(Part(p.name, p.material, p.element, n_off, n_off + mesh.n_nodes,
                                e_off, e_off + mesh.n_tets))
        n_off += mesh.n_nodes
        e_off += mesh.n_tets
    X = np.ascontiguousarray(np.concatenate(X_blocks))
    if 4 * e_off > INDEX_MAX or n_off > INDEX_MAX:
        raise InputError("mesh", f"{n_off} nodes and {e_off} elements exceed the int32 index tables "
                                 f"({INDEX_MAX} nodes, {INDEX_MAX // 4} elements)", "split the job")
    tets = np.ascontiguousarray(np.concatenate(T_blocks), dtype=INDEX)
    numbering = (Numbering(np.concatenate(node_user_blocks), np.concatenate(elem_user_blocks)) if renumber
                 else Numbering())
    return X, tets, model_parts, numbering


def _element_groups(model_parts: list[Part]) -> list[ElementGroup]:
    """Consecutive parts of one (material model, element formulation) merged into one group."""
    groups: list[ElementGroup] = []
    for part in model_parts:
        g = (part.material.model, part.element)
        if groups and (groups[-1].model, groups[-1].element) == g:
            groups[-1].elem_stop, groups[-1].node_stop = part.elem_stop, part.node_stop
        else:
            groups.append(ElementGroup(g[0], g[1], part.elem_start, part.elem_stop, part.node_start, part.node_stop))
    return groups


def _material_tables(parts: list[PartInput], order: list[int], model_parts: list[Part], m: int) -> MaterialTables:
    """The distinct material objects (first use in model order), each element's material and
    the moduli and hardening tables as arrays."""
    materials, mat_index = [], {}
    for i in order:
        if id(parts[i].material) not in mat_index:
            mat_index[id(parts[i].material)] = len(materials)
            materials.append(parts[i].material)
    elem_mat = np.empty(m, dtype=INDEX)
    for i, part in zip(order, model_parts):
        elem_mat[part.elem_start:part.elem_stop] = mat_index[id(parts[i].material)]
    M = len(materials)
    mat_K = np.array([mt.bulk_modulus for mt in materials])
    mat_mu = np.array([mt.shear_modulus for mt in materials])
    rows = max((len(mt.hardening) for mt in materials if isinstance(mt, J2)), default=1)
    hard_eps = np.zeros((M, rows))
    hard_sig = np.zeros((M, rows))
    hard_slope = np.zeros((M, rows))
    hard_n = np.ones(M, dtype=INDEX)
    for k, mt in enumerate(materials):
        if isinstance(mt, J2):
            e_, s_ = mt.table()
            hard_eps[k, :e_.size], hard_sig[k, :s_.size] = e_, s_
            hard_slope[k, :e_.size] = hardening_slopes(e_, s_, mt.final_slope)
            hard_n[k] = e_.size
    return MaterialTables(materials=materials, elem_mat=elem_mat, mat_K=mat_K, mat_mu=mat_mu, hard_eps=hard_eps,
                          hard_sig=hard_sig, hard_slope=hard_slope, hard_n=hard_n)


def hardening_slopes(eps: np.ndarray, sig: np.ndarray, final_slope: float) -> np.ndarray:
    """Slopes h_j = (sig_j+1 - sig_j) / (eps_j+1 - eps_j) (MPa) of a hardening table's n - 1
    segments, then ``final_slope`` past the last row: the divisions the return map
    (``material._kernels.return_map``) made per element and step, made once (IEEE division
    element by element, so the same bits)."""
    return np.append((sig[1:] - sig[:-1]) / (eps[1:] - eps[:-1]), final_slope)


def _part_maps(parts: list[PartInput], order: list[int], model_parts: list[Part], n: int, m: int):
    """(elem_part (m,), node_part (n,), initial_velocity (n, 3) mm/s): each element's and node's
    part index and each node's initial velocity (its part's)."""
    elem_part = np.empty(m, dtype=np.int64)
    node_part = np.empty(n, dtype=np.int64)
    initial_velocity = np.zeros((n, 3))
    for ip, (i, part) in enumerate(zip(order, model_parts)):
        elem_part[part.elem_start:part.elem_stop] = ip
        node_part[part.node_start:part.node_stop] = ip
        initial_velocity[part.node_start:part.node_stop] = np.asarray(parts[i].velocity, dtype=np.float64)
    return elem_part, node_part, initial_velocity


def _reference_geometry(X: np.ndarray, tets: np.ndarray, has_elastic: bool) -> Geometry:
    """Reference volumes det(D) / 6 (D the edge matrix, columns the edges from node 0) and, when
    any part is elastic, the inverse edge matrices its kernel needs."""
    m = tets.shape[0]
    d = X[tets[:, 1:]] - X[tets[:, :1]]  # (m, 3 edges, 3 coords)
    D = np.transpose(d, (0, 2, 1))  # columns are edges
    volume0 = np.linalg.det(D) / 6.0
    dref_inv = np.ascontiguousarray(np.linalg.inv(D).reshape(m, 9)) if has_elastic else np.zeros((0, 9))
    return Geometry(X=X, tets=tets, volume0=np.ascontiguousarray(volume0), dref_inv=dref_inv)


def _scaled_masses(parts: list[PartInput], order: list[int], model_parts: list[Part], geometry: Geometry,
                   tables: MaterialTables, b1: float, mass_scaling: dict | None, dt_safety: float) -> Masses:
    """Element densities after each part's mass scaling (``build_model``), the lumped nodal
    masses (a quarter of each element's mass to each of its nodes) with and without scaling;
    records each Part's mass and added mass."""
    X, tets, volume0 = geometry.X, geometry.tets, geometry.volume0
    elem_mat, n = tables.elem_mat, X.shape[0]
    rho0 = np.array([mt.density for mt in tables.materials])[elem_mat]
    dt_ref = reference_increments(X, tets, volume0, rho0, tables.mat_K[elem_mat], tables.mat_mu[elem_mat], b1)
    scale = np.ones(tets.shape[0])
    targets = []
    for i, part in zip(order, model_parts):
        spec = parts[i].mass_scaling if parts[i].mass_scaling is not None else mass_scaling
        if spec and "target_dt" in spec:
            targets.append(float(spec["target_dt"]))
        sl = slice(part.elem_start, part.elem_stop)
        scale[sl] = _mass_scale(spec, dt_ref[sl], dt_safety, f"part.{part.name}.mass_scaling")
    elem_rho = rho0 * scale
    mass_unscaled = np.bincount(tets.ravel(), weights=np.repeat(rho0 * volume0 / 4.0, 4), minlength=n)
    mass = np.bincount(tets.ravel(), weights=np.repeat(elem_rho * volume0 / 4.0, 4), minlength=n)
    for part in model_parts:
        sl = slice(part.node_start, part.node_stop)
        part.mass = float(mass[sl].sum())
        part.added_mass = float(mass[sl].sum() - mass_unscaled[sl].sum())
    return Masses(elem_rho=elem_rho, mass=mass, mass_unscaled=mass_unscaled, inv_mass=1.0 / mass,
                  target_dt=max(targets) if targets else None)


def _node_topology(geometry: Geometry, tables: MaterialTables, elem_part: np.ndarray,
                   node_part: np.ndarray) -> Topology:
    """The CSR node -> element table, the reference volume around each node and each node's
    bulk modulus (that of its first element's material)."""
    tets, volume0, n = geometry.tets, geometry.volume0, geometry.X.shape[0]
    node_ptr, node_elems, node_slots = _node_element_csr(tets, n)
    node_volume0 = np.bincount(tets.ravel(), weights=np.repeat(volume0, 4), minlength=n)
    node_K = tables.mat_K[tables.elem_mat[node_elems[node_ptr[:-1]]]]
    return Topology(elem_part=elem_part, node_part=node_part, node_ptr=node_ptr, node_elems=node_elems,
                    node_slots=node_slots, node_volume0=node_volume0, node_K=np.ascontiguousarray(node_K))


def locality_order(tets: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(new index of each node, element order): reverse Cuthill-McKee on the node graph (nodes
    joined when they share an element; scipy.sparse.csgraph), then the elements sorted by their
    smallest, then second smallest new node index. ``tets`` (m, 4) local to one part."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    if tets.shape[0] == 0:
        return np.arange(n), np.arange(0)
    i = np.repeat(tets, 4, axis=1).ravel()
    j = np.tile(tets, (1, 4)).ravel()
    graph = coo_matrix((np.ones(i.size, dtype=np.int8), (i, j)), shape=(n, n)).tocsr()
    perm = reverse_cuthill_mckee(graph, symmetric_mode=True)  # perm[new] = old
    node_new = np.empty(n, dtype=np.int64)
    node_new[perm] = np.arange(n)
    renum = np.sort(node_new[tets], axis=1)
    elem_order = np.lexsort((renum[:, 1], renum[:, 0]))
    return node_new, elem_order.astype(np.int64)


#: Largest mass-scaling factor: it lengthens dt 1e6-fold, and the physical mass stays above
#: float64's round-off of the scaled one (2.2e-16 x 1e12 = 2e-4), so the added mass is still
#: known (the summary's added_mass_per_part divides by the physical mass).
MAX_MASS_SCALING_FACTOR = 1e12


def _mass_scale(spec, dt_e, safety, field_name) -> np.ndarray:
    if not spec:
        return np.ones_like(dt_e)
    unknown = set(spec) - {"factor", "target_dt"}
    if unknown or len(spec) != 1:
        raise InputError(field_name, f"expected exactly one of 'factor' or 'target_dt', got {sorted(spec)}",
                         "e.g. mass_scaling = { target_dt = 2.0e-8 }")
    if "factor" in spec:
        f = float(spec["factor"])
        if not 1.0 <= f <= MAX_MASS_SCALING_FACTOR:
            raise InputError(field_name + ".factor", f"must lie in [1, {MAX_MASS_SCALING_FACTOR:g}], got {f}",
                             "a factor f lengthens the increment by sqrt(f) only")
        return np.full_like(dt_e, f)
    target = float(spec["target_dt"])
    if not target > 0:
        raise InputError(field_name + ".target_dt", f"must be a positive time (s), got {target}")
    return np.maximum(1.0, (target / (safety * dt_e)) ** 2)


def _node_element_csr(tets: np.ndarray, n: int):
    flat = tets.ravel()
    order = np.argsort(flat, kind="stable")
    counts = np.bincount(flat, minlength=n)
    if np.any(counts == 0):
        raise InputError("mesh", "a node belongs to no element")
    ptr = np.zeros(n + 1, dtype=INDEX)
    np.cumsum(counts, out=ptr[1:])
    elems = (order // 4).astype(INDEX)
    return ptr, np.ascontiguousarray(elems), np.ascontiguousarray(order, dtype=INDEX)


def new_state(model: Model) -> State:
    """A state at rest in the reference configuration (initial velocities applied)."""
    n, m = model.n_nodes, model.n_elements
    any_anp = any(g.nodal_pressure for g in model.groups)
    statevars = []
    for g in model.groups:
        statevars.append(np.zeros((g.n_elements, J2.n_state)) if g.model == "j2" else None)
    estimate, ritz = new_estimate(n)
    if model.numbering.node_user is not None:  # the same start vector on the same node, renumbered or not
        ritz = np.ascontiguousarray(ritz[model.numbering.node_user])
    return State(x=model.geometry.X.copy(), v=model.initial_velocity.copy(), fint=np.zeros((n, 3)),
                 force=np.zeros((n, 3)), fe=np.zeros((m, 4, 3)), elem_dt=np.zeros(m), w_int=np.zeros(n), w_visc=np.zeros(m),
                 vol_cur=np.zeros(m if any_anp else 0), pressure=np.zeros(n if any_anp else 0), statevars=statevars,
                 estimate=estimate, ritz=ritz)
