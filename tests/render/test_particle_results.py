"""Per-particle results of a compaction run, against geometry and statics."""

import h5py
import numpy as np
import pytest

from mpfem.post.particles import enclosed_volumes

#: Share of the top reaction by which the force across a horizontal cut may differ from it: the
#: reaction itself fluctuates by ~1 % between rows and the top and bottom walls differ by up to
#: 5.1 % over the last quarter of this run (measured; the test checks it stays below
#: DYNAMIC_NOISE_MAX), the inertia of the upper layer being of the same order. Measured with the
#: identified default hardening law (commit 9b8a824): its 19 MPa initial yield roughly halves
#: the final reaction (8.3 N, against 14.9 N with the earlier invented law, whose run measured
#: 1.7 % and was bounded by 2 %); the cut then agreed to 0.12 % (0.41 % before).
CUT_TOLERANCE = 0.05
DYNAMIC_NOISE_MAX = 0.06
def test_coordination_of_a_simple_cubic_cluster_is_its_geometric_count(cluster_run):
    """Eight spheres on a simple cubic 2x2x2 lattice, 1 % of a radius apart: pressed axially they
    flatten against their axial neighbour and bulge into their two lateral ones, never reaching
    the diagonal ones (at sqrt(2) and sqrt(3) spacings). Geometry bounds the count: no particle
    has more than 3 contacts in any history row, and every touching pair of every snapshot is a
    pair of lattice neighbours. Statics sets the load path: the axial pairs touch first (the top
    wall pushes the upper layer onto the lower one), so every snapshot with any contact has all
    four axial pairs touching. The lateral gaps close as the bulge grows (they open and shut
    while they carry little force: 0.3-11 % of the axial force in the snapshots, measured): at 20 % axial
    strain every lateral gap has closed, and the last row and snapshot show the geometric count,
    3 contacts each, 12 pairs. (This replaces a share of late rows with all eight at 3, a
    measured threshold that depended on when in the last quarter the last lateral gap closed.)"""
    folder, result, _ = cluster_run
    ijk = np.array(list(np.ndindex(2, 2, 2)))
    with h5py.File(folder / "compact.h5") as f:
        z = f["history/particles/coordination"][()]
        snapshots = [f["snapshots"][name] for name in sorted(f["snapshots"])]
        rows = [g.attrs["row"] for g in snapshots]
        pairs = [{k: v[()] for k, v in g["pairs"].items()} for g in snapshots]
    assert z.max() == 3.0
    for row, p in zip(rows, pairs):
        touching = p["normal_force"] > 0
        step = np.abs(ijk[p["part_a"][touching]] - ijk[p["part_b"][touching]])
        assert np.all(step.sum(axis=1) == 1), f"a non-neighbour pair touches at row {row}"
        if touching.any():
            assert np.sum(step[:, 2] == 1) == 4, f"an axial contact is open at row {row}"
    assert np.all(z[-1] == 3.0)
    assert rows[-1] == len(z) - 1 and np.sum(pairs[-1]["normal_force"] > 0) == 12
    assert result.summary["mean_coordination_final"] == pytest.approx(3.0)


def test_force_across_a_horizontal_cut_balances_the_top_wall(cluster_run):
    """Statics of the upper layer (centroids above the mid-plane): the top wall pushes it down,
    the lateral walls are frictionless (no vertical force), so the vertical contact force the
    lower layer exerts on it equals the top wall's reaction, up to the layer's inertia."""
    folder, result, _ = cluster_run
    walls = result.result.history["walls"]
    top, bottom = walls["z1"]["force"][:, 2], -walls["z0"]["force"][:, 2]
    n = top.size
    noise = np.max(np.abs(top[3 * n // 4:] - bottom[3 * n // 4:]) / top[3 * n // 4:])
    assert noise < DYNAMIC_NOISE_MAX
    with h5py.File(folder / "compact.h5") as f:
        g = f["snapshots"][sorted(f["snapshots"])[-1]]
        row = g.attrs["row"]
        pairs = {k: v[()] for k, v in g["pairs"].items()}
        centroid_z = f["history/particles/centroid"][row, :, 2]
    assert row == n - 1
    upper = centroid_z > 0.5 * (centroid_z.max() + centroid_z.min())
    a, b, fz = pairs["part_a"], pairs["part_b"], pairs["force"][:, 2]
    on_upper = np.sum(np.where(upper[a] & ~upper[b], fz, 0.0)) - np.sum(np.where(upper[b] & ~upper[a], fz, 0.0))
    assert upper.sum() == 4
    assert on_upper == pytest.approx(top[-1], rel=CUT_TOLERANCE)


def test_particle_volumes_match_the_volumes_their_surfaces_enclose(cluster_run):
    """The deformed volume of each particle (sum of its tets) equals the volume its deformed
    surface encloses (divergence theorem on the stored snapshot, a different path) within the
    float32 rounding of the snapshot (1e-5), and at row 0 they sum to the packing's solid volume."""
    folder, result, _ = cluster_run
    with h5py.File(folder / "compact.h5") as f:
        vol = f["history/particles/volume"][()]
        tris = f["mesh/surface_triangles"][()].astype(np.int64)
        part = f["mesh/surface_part"][()].astype(np.int64)
        g = f["snapshots"][sorted(f["snapshots"])[-1]]
        x, row = g["x"][()].astype(np.float64), g.attrs["row"]
    assert vol.shape == (result.macro["relative_density"].size, 8)
    assert np.allclose(enclosed_volumes(x, tris, part, 8), vol[row], rtol=1e-5)
    rd0 = result.summary["relative_density_initial"]
    assert vol[0].sum() == pytest.approx(rd0 * np.prod(result.macro["L"][0]), rel=1e-12)
    assert np.all(vol[-1] < vol[0])  # compressed: every particle lost volume


def test_particles_csv_and_coordination_plot_are_written(cluster_run):
    """particles.csv: one row per particle and snapshot with the documented columns;
    coordination.png exists; the summary carries mean_coordination_final."""
    from mpfem.compaction.particles import CSV_COLUMNS

    folder, result, _ = cluster_run
    lines = (folder / "particles.csv").read_text().splitlines()
    assert lines[0].split(",") == list(CSV_COLUMNS)
    with h5py.File(folder / "compact.h5") as f:
        n_snap = len(f["snapshots"])
    assert len(lines) - 1 == 8 * n_snap
    assert (folder / "coordination.png").stat().st_size > 0
    assert "mean_coordination_final" in result.summary


def test_pair_forces_add_up_to_each_particles_contact_force(cluster_run):
    """Momentum bookkeeping of ``particle_pairs`` against the kernels' own scatter of the pair
    forces to the nodes (``part_forces``, another path): on every particle the pairs' forces
    (+force as part_a, -force as part_b) sum to its total contact force, to round-off."""
    _, result, test = cluster_run
    model, state = result.result.model, result.result.state
    contact = next(t for t in test._terms if hasattr(t, "particle_pairs"))
    pairs = contact.particle_pairs(model, state)
    total = np.zeros((8, 3))
    np.add.at(total, pairs["part_a"], pairs["force"])
    np.add.at(total, pairs["part_b"], -pairs["force"])
    expected = contact.part_forces(model)
    assert np.allclose(total, expected, rtol=0, atol=1e-9 * np.abs(expected).max())
    assert np.all(pairs["part_a"] < pairs["part_b"])
    # the normal part is most of the force in a frictionless contact
    assert np.all(np.linalg.norm(pairs["force"], axis=1) <= pairs["normal_force"] * (1 + 1e-9))


#: Round-off bound of the two particle-stress paths, in units of eps x (elements of the particle
#: + TERM_ROUNDINGS) x the particle's largest element stress: both sum n_p terms in element order
#: (recursive summation, each addition at most eps times the partial sum, |partial| <= sum |v
#: sigma| <= V_p max |sigma|), and a term differs between the paths by a few roundings (tau' /
#: J x v against tau' V0, J itself from v / V0 or from 6v / (6 V0): at most 8).
TERM_ROUNDINGS = 8


def _element_path(model, state):
    """The per-particle measures from the (m, 6) element stresses (the recorder's path before
    session 8, kept in ``element_stresses`` for the snapshots): the reference."""
    from mpfem.compaction.particles import current_volumes, element_stresses
    from mpfem.post.particles import particle_measures

    stress, eqps = element_stresses(model, state)  # recomputes state.vol_cur and state.pressure at state.x
    out = particle_measures(state.x, model.geometry.tets, model.topology.elem_part, len(model.parts), stress, eqps,
                            current_volumes(model, state))
    return out, stress


def _assert_round_off(new, old, stress, model):
    P = len(model.parts)
    part = model.topology.elem_part
    n_p = np.bincount(part, minlength=P)
    scale = np.zeros(P)
    np.maximum.at(scale, part, np.abs(stress).max(axis=1))
    bound = np.finfo(float).eps * (n_p + TERM_ROUNDINGS) * scale
    assert np.all(np.abs(new["stress"] - old["stress"]) <= bound[:, None])
    for key in ("mean_stress", "von_mises"):  # invariants: 1-Lipschitz (mean) and sqrt(3/2) x 2 (von Mises) in the components
        assert np.all(np.abs(new[key] - old[key]) <= 3.0 * bound), key
    return bound


def test_particle_stress_from_the_state_is_the_element_path_to_round_off(cluster_run):
    """The recorder's per-particle stress read from the J2 state (``state_particle_measures``:
    V0 tau' + v p_e summed per particle, no (m, 6) element stresses) against the element path
    (``element_stresses`` then ``particle_measures``, another code path): on the plastic final
    state of the cluster (tet4-anp), the stress, its mean and von Mises within the summation
    bound above (~1e-13 of the largest element stress); volume, centroid and eqps to the bit
    (the same products in the same order: the kernels' current volumes are those of state.x
    when the recorder runs, which the element path recomputes). The same bits on 1 and 2
    threads (the passes are serial)."""
    import numba

    from mpfem.compaction.particles import state_particle_measures

    _, result, _ = cluster_run
    model, state = result.result.model, result.result.state
    runs = []
    for threads in (1, 2) if numba.config.NUMBA_NUM_THREADS >= 2 else (1,):
        before = numba.get_num_threads()
        numba.set_num_threads(threads)
        try:
            runs.append(state_particle_measures(model, state))
        finally:
            numba.set_num_threads(before)
    for other in runs[1:]:
        assert all(other[k].tobytes() == runs[0][k].tobytes() for k in runs[0])
    new = runs[0]
    old, stress = _element_path(model, state)
    assert all(g.nodal_pressure and g.model == "j2" for g in model.groups)
    assert new["equivalent_plastic_strain"].min() > 0.0  # plastic everywhere: tau' carries the load
    for key in ("volume", "centroid", "equivalent_plastic_strain"):
        assert new[key].tobytes() == old[key].tobytes(), key
    bound = _assert_round_off(new, old, stress, model)
    assert np.all(bound < 1e-12 * np.abs(old["stress"]).max())  # the bound is round-off, not a loose band


def test_particle_stress_of_mixed_groups_is_the_element_path_to_round_off(cluster_run):
    """The same comparison on the cluster's state with its particles split into three element
    groups: tet4-anp J2 (particles 0-2), plain-tet J2 (3-5: p = K ln J / J of the element's own J,
    its volume from x) and elastic (6-7: the neo-Hookean element stresses, the recorder's
    fallback). Both paths read the same arrays, so the formulas and the groups' bookkeeping are
    compared, not the physics of switching an element mid-run."""
    import dataclasses

    from mpfem.compaction.particles import state_particle_measures
    from mpfem.solver.model import ElementGroup, _reference_geometry

    _, result, _ = cluster_run
    model, state = result.result.model, result.result.state
    (g,), sv = model.groups, state.statevars[0]
    cut = [model.parts[k].elem_start for k in (3, 6)]
    ncut = [model.parts[k].node_start for k in (3, 6)]
    kinds = (("j2", "tet4-anp"), ("j2", "tet4"), ("elastic", "tet4"))
    bounds = [(g.elem_start, g.node_start), (cut[0], ncut[0]), (cut[1], ncut[1]), (g.elem_stop, g.node_stop)]
    groups = [ElementGroup(kind, element, e0, e1, n0, n1)
              for (kind, element), (e0, n0), (e1, n1) in zip(kinds, bounds[:-1], bounds[1:])]
    mixed = dataclasses.replace(model, groups=groups,
                                geometry=_reference_geometry(model.geometry.X, model.geometry.tets, True))
    statevars = [sv[: cut[0] - g.elem_start], sv[cut[0] - g.elem_start: cut[1] - g.elem_start], None]
    mixed_state = dataclasses.replace(state, statevars=statevars)
    new = state_particle_measures(mixed, mixed_state)
    old, stress = _element_path(mixed, mixed_state)
    for key in ("volume", "centroid", "equivalent_plastic_strain"):
        assert new[key].tobytes() == old[key].tobytes(), key  # both from current_volumes
    # the plain tets' volumes from x, the others' the kernels': the volumes the deformed surfaces
    # enclose (divergence theorem, another path), to round-off
    enclosed = enclosed_volumes(state.x, model.surface_triangles, model.surface_part, len(model.parts))
    assert np.allclose(new["volume"], enclosed, rtol=1e-12, atol=0)
    assert np.all(new["equivalent_plastic_strain"][6:] == 0.0) and np.all(new["equivalent_plastic_strain"][:6] > 0)
    _assert_round_off(new, old, stress, mixed)
