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
