"""The periodic contact's springs and increment (issue 14): the master stiffness continuous across
edges, the rows the periodic term hands the solver against an independently assembled operator,
and the energy balance of a sphere pressed on its own images."""

import math

import numpy as np
import pytest

from contact_setups import MCC
from mpfem.contact.penalty import ROW_SUM_HEADROOM, ParticleContact
from mpfem.contact.periodic import PeriodicContact
from mpfem.solver.model import PartInput, build_model, new_state

#: Tangential step (mm) of the slave node's walk over the master (a facet is ~0.15 mm across).
WALK_STEP = 2.0e-4
#: Central-difference step (mm) of the assembled contact operator: small against the overlaps
#: (~0.01-0.03 mm) and the facets, large against round-off of the forces (~1e-16 N).
FD_STEP = 1.0e-7


def _pressed_spheres(coarse_spheres, master_stiffness):
    """The two coarse balls pushed 0.02 mm into each other (model, bound contact, state)."""
    a, b = coarse_spheres
    model = build_model([PartInput("a", a, MCC, "tet4"), PartInput("b", b, MCC, "tet4")])
    contact = ParticleContact(penalty_scale=10.0, master_stiffness=master_stiffness)
    contact.bind(model)
    state = new_state(model)
    pb = model.parts[model.part_index("b")]
    state.x[pb.node_start:pb.node_stop, 2] -= 0.04
    return model, contact, state


def _walk(coarse_spheres, master_stiffness):
    """The deepest slave node of ball b walked tangentially over ball a's facets: (spring k of its
    pair with a at each place (N/mm), master facet at each place)."""
    model, contact, state = _pressed_spheres(coarse_spheres, master_stiffness)
    contact.apply(model, state)
    owner = contact._slot_owner()
    pb = model.parts[model.part_index("b")]
    slaves = contact.slaves[owner]
    mine = np.flatnonzero((slaves >= pb.node_start) & (slaves < pb.node_stop) & (contact.p_tri >= 0))
    j = mine[np.argmin(contact.p_g[mine])]
    node = int(slaves[j])
    x0 = state.x[node].copy()
    spring, facet = [], []
    for s in np.arange(-0.06, 0.06, WALK_STEP):
        state.x[node] = x0 + s * np.array([1.0, 0.0, 0.0])
        state.force[:] = 0.0
        contact.apply(model, state)
        jj = np.flatnonzero(contact._slot_owner() == owner[j])
        jj = jj[contact.search.slot_part[jj] == model.part_index("a")][0]
        assert contact.p_g[jj] < 0.0  # in contact all along
        spring.append(contact.p_k[jj])
        facet.append(int(contact.p_tri[jj]))
    return np.array(spring), np.array(facet)


def test_nodal_master_stiffness_is_continuous_across_the_masters_edges(coarse_spheres):
    """A slave node pressed ~0.02 mm into a coarse ball (facets 0.15 mm, springs k_t = f K A^2 / V
    of each facet's element, all different), walked over 0.12 mm of its surface in steps of
    2e-4 mm across master edges. Facet rule: the pair's spring jumps where the nearest facet
    changes, by the ratio of the two facets' springs (asserted > 5 %: the walk sees it; where
    the closest point lies on the shared edge itself, both facets are equally near and round-off
    picks one: the force chatters). Nodal rule (the master's stiffness interpolated at the
    closest point from the facets' mean around each node): between neighbouring places the spring
    moves only by its slope over one step (< 1 % of it; the interpolation's gradient ~k / 0.15 mm
    times 2e-4 mm is ~0.1 %). Reference: the continuity of the interpolation on a shared edge
    (both facets give the same nodes' values). The force's direction still turns at such an
    edge (a node inside near a convex edge meets the nearer facet's plane: node-to-surface
    contact), not checked here."""
    k_facet, t_facet = _walk(coarse_spheres, "facet")
    k_nodal, t_nodal = _walk(coarse_spheres, "nodal")
    assert np.count_nonzero(np.diff(t_nodal)) >= 2 and np.array_equal(t_facet, t_nodal)  # edges crossed
    crossing = np.flatnonzero(np.diff(t_facet) != 0)

    def jumps(k):
        return np.abs(np.diff(k))[crossing] / k[crossing]

    print("facet jumps", jumps(k_facet).round(4), "nodal jumps", jumps(k_nodal).round(5))
    assert jumps(k_facet).max() > 0.05
    assert jumps(k_nodal).max() < 0.01


def test_master_stiffness_defaults_to_nodal_everywhere_and_facet_stays_an_option():
    """The one rule for every contact: the term's default, a scene's [contact] without the key,
    and the compaction cell's scene are "nodal"; "facet" is accepted (older results), also from
    the compaction file ([contact] master_stiffness); another value is an InputError naming the
    field (scene and term)."""
    from mpfem.compaction.cell import CompactionSpec, CompactionTest
    from mpfem.compaction.config import parse_config
    from mpfem.errors import InputError
    from mpfem.scene import _contact

    assert ParticleContact().master_stiffness == "nodal"
    assert _contact({}, ["a", "b"]).master_stiffness == "nodal"
    assert _contact({"master_stiffness": "facet"}, ["a", "b"]).master_stiffness == "facet"
    assert _contact(CompactionTest(CompactionSpec()).scene_dict()["contact"], ["a"]).master_stiffness == "nodal"
    facet = CompactionSpec(**parse_config({"contact": {"master_stiffness": "facet"}})["spec"])
    assert CompactionTest(facet).scene_dict()["contact"]["master_stiffness"] == "facet"
    with pytest.raises(InputError, match="contact.master_stiffness"):
        _contact({"master_stiffness": "edge"}, ["a", "b"])
    with pytest.raises(InputError, match="contact.master_stiffness"):
        ParticleContact(master_stiffness="edge")


@pytest.fixture(scope="module")
def squeezed_sphere():
    """One frictionless sphere (R 0.5, sc lattice, mesh 0.15, the probe's) in a periodic cell of edge 0.96:
    it overlaps its own images by 0.03-0.04 mm on every face (self-image pairs only), the periodic
    term bound and applied at rest, with the shipped compaction contact (penalty scale 1, the
    default nodal master stiffness)."""
    from mpfem.compaction.cell import COMPACTION_PENALTY_SCALE, CompactionSpec, CompactionTest
    from mpfem.mesh.lattice import lattice_packing
    from mpfem.scene import Scene

    packing = lattice_packing("sc", 1, 0.5, 1.0, 0.15)
    test = CompactionTest(CompactionSpec(cell="periodic", to_strain=0.1, model="elastic"), packing=packing)
    model = Scene.from_dict(test.scene_dict()).build_model()
    L = np.full(3, 0.96)
    term = PeriodicContact(ParticleContact(penalty_scale=COMPACTION_PENALTY_SCALE), lambda t: (L, np.zeros(3)))
    term.bind(model)
    state = new_state(model)
    term.apply(model, state)

    def forces(x):
        state.x[:] = x
        state.force[:] = 0.0
        term.apply(model, state)
        return state.force.ravel().copy()

    x0 = model.geometry.X.copy()
    n = model.n_nodes
    Kc = np.zeros((3 * n, 3 * n))
    for j in range(3 * n):
        xp, xm = x0.copy(), x0.copy()
        xp.flat[j] += FD_STEP
        xm.flat[j] -= FD_STEP
        Kc[:, j] = -(forces(xp) - forces(xm)) / (2.0 * FD_STEP)
    forces(x0)
    return model, term, state, Kc


def test_periodic_rows_bound_the_assembled_contact_operator(squeezed_sphere):
    """The row sums the periodic term hands the solver (the inner term's rows of the real and the
    ghost nodes, the ghosts' folded onto their sources) bound lambda_max(M^-1 K_c), K_c the
    contact stiffness assembled here by central differences of the folded contact forces on the
    real nodes (scipy eigh of the symmetric part): an independent operator, with the ghosts'
    geometry, the self-image pairs (slave and master in one body) and the geometric terms of
    the normals. Bound: the rows without their headroom (Gershgorin); tight within the factor of
    a contact patch (above a quarter of it, as test_pairs asserts for two blocks)."""
    linalg = pytest.importorskip("scipy.linalg")
    model, term, _, Kc = squeezed_sphere
    assert term.inner.record()["active_pairs"] >= 12  # six caps on their images, both passes
    nodes, rows = term.penalty_springs(model)
    bound = float(np.max(rows / ROW_SUM_HEADROOM / model.masses.mass[nodes]))
    inv_sqrt_m = 1.0 / np.sqrt(np.repeat(model.masses.mass, 3))
    A = 0.5 * (Kc + Kc.T) * np.outer(inv_sqrt_m, inv_sqrt_m)
    lam = linalg.eigh(A, eigvals_only=True)[-1]
    print("lambda", lam, "bound", bound, lam / bound)
    assert 0.25 * bound < lam <= bound


def test_periodic_increment_is_stable_for_the_assembled_operator(squeezed_sphere):
    """The increment the solver takes from the periodic term's springs (its penalty_increment,
    before dt_safety) against the critical increment 2 / sqrt(lambda_max(M^-1 (K_e + K_c))) of
    the assembled operator: K_e the elements' elastic tangent (the solver's matrix-free product,
    column by column), K_c the contact's by central differences (scipy eigh). The solver's bound
    adds each node's springs to its element bound (2 / dt_a)^2, a per-node estimate, not
    Weyl's sum: this checks that it is safe here (the element and the contact modes of a cap
    couple)."""
    linalg = pytest.importorskip("scipy.linalg")
    from mpfem.solver.increment import TangentOperator
    from mpfem.solver.simulation import penalty_increment

    model, term, state, Kc = squeezed_sphere
    n = model.n_nodes
    op = TangentOperator(model, state.x)
    Ke = np.zeros((3 * n, 3 * n))
    for j in range(3 * n):
        u = np.zeros((n, 3))
        u.flat[j] = 1.0
        Ke[:, j] = op.stiffness(u).ravel()
    inv_sqrt_m = 1.0 / np.sqrt(np.repeat(model.masses.mass, 3))
    A = (0.5 * (Ke + Ke.T) + 0.5 * (Kc + Kc.T)) * np.outer(inv_sqrt_m, inv_sqrt_m)
    lam = linalg.eigh(A, eigvals_only=True)[-1]
    dt_crit = 2.0 / math.sqrt(lam)
    dt_solver = penalty_increment(model, [term])
    print("critical", dt_crit, "solver", dt_solver)
    assert dt_solver <= dt_crit
