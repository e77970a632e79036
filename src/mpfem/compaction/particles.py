"""Per-particle histories and surface snapshots of a compaction run (what ``mpfem render`` reads).

``ParticleRecorder`` is called at every history row of a ``CompactionTest``. Per row it keeps
the per-particle measures of ``mpfem.post.particles`` (centroid, deformed volume, mean and von
Mises stress, equivalent plastic strain, coordination number, contact area, largest contact
force); at every ``SNAPSHOT_DENSITY_STEP`` of relative density, up or down (and at the first
and last rows), it also keeps a snapshot: the surface node positions, three element fields on
the surface triangles and the touching pairs. ``write`` adds them to compact.h5 (docs/hdf5.md) and writes
particles.csv and coordination.png.

The particle stresses come straight from the kernels' state (``state_particle_measures``): the
J2 state variables hold the deviatoric Kirchhoff stress tau' (Cauchy deviator tau' / J), the
averaged-nodal-pressure tet the nodal Cauchy mean stress ``state.pressure`` (its element value
the mean of its four nodes); plain tets have p = K ln J / J of their own J. A J2 group's
particle sums V0 tau' + v p take one serial pass over its elements (``post.ParticleSums.add_j2``),
without the (m, 6) element stresses; elastic groups and the snapshots' surface fields use the
element stresses (``element_stresses``, the force kernels' own).

Cost: a row 0.024 CPU s at 1,000 particles (719,089 tets, one thread, loaded machine; 0.073 s
with the element stresses before session 8), 0.5 % of the 50 steps between rows
(benchmarks/bench_rows.py, docs/performance.md "History rows at scale (session 8)"); a snapshot
12 bytes per surface node plus 12 per surface triangle (float32), 46 kB on the 8-granule test
packing (38 kB in the file, gzip).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mpfem.post.particles import (PARTICLE_QUANTITIES, ParticleSums, contact_measures, element_volumes,
                                  mean_stress, surface_areas, von_mises)

#: A snapshot is kept each time the relative density has grown by this much since the last one
#: (about 25 snapshots for a 0.6 -> 0.85 compaction; enough for --pictures and --at-density).
SNAPSHOT_DENSITY_STEP = 0.01
#: A row within this fraction of a step from the next snapshot density counts as reaching it
#: (round-off in the wall positions must not skip a snapshot).
DENSITY_STEP_SLACK = 1e-9
#: Fields kept on the surface triangles of a snapshot (MPa, MPa, -).
SNAPSHOT_FIELDS = ("von_mises", "pressure", "eqps")
#: Per-particle quantities a material's history averages weighted by deformed particle volume.
MATERIAL_WEIGHTED = ("mean_stress", "von_mises", "equivalent_plastic_strain")
#: Columns of particles.csv (one row per particle and snapshot).
CSV_COLUMNS = ("row", "particle", "time", "relative_density", "centroid_x", "centroid_y", "centroid_z", "volume",
               "mean_stress", "von_mises", "equivalent_plastic_strain", "coordination", "contact_area",
               "max_contact_force")


def current_volumes(model, state) -> np.ndarray:
    """(m,) deformed element volumes (mm^3): the kernels' own where they keep them (tet4-anp
    groups, ``state.vol_cur``, no copy when every group is one), the other groups' from x."""
    tets = model.geometry.tets
    if state.vol_cur.size != model.n_elements:
        return element_volumes(state.x, tets)
    if all(g.nodal_pressure for g in model.groups):
        return state.vol_cur
    v = state.vol_cur.copy()
    for g in model.groups:
        if not g.nodal_pressure:
            v[g.elem_start:g.elem_stop] = element_volumes(state.x, tets[g.elem_start:g.elem_stop])
    return v


def element_stresses(model, state) -> tuple[np.ndarray, np.ndarray]:
    """(m, 6) element Cauchy stresses (MPa, tension positive, (xx, yy, zz, xy, yz, zx)), the
    force kernels' own (``InternalForce.element_stresses``), and (m,) equivalent plastic
    strains from the J2 state variables (zero in elastic parts)."""
    from mpfem.material.base import J2
    from mpfem.solver.terms import InternalForce

    stress = InternalForce().element_stresses(model, state)
    eqps = np.zeros(model.n_elements)
    for g, sv in zip(model.groups, state.statevars):
        if sv is not None:
            eqps[g.elem_start:g.elem_stop] = sv[:, J2.eqps_slot]
    return stress, eqps


def state_particle_measures(model, state) -> dict:
    """``particle_measures`` of the state without the (m, 6) element stresses: J2 groups from
    their state (``ParticleSums.add_j2``: V0 tau' and v p_e summed per particle, one serial
    pass a group), elastic groups from ``element_stresses`` (then computed for the whole model).

    Reads ``state.vol_cur`` and ``state.pressure`` as the kernels left them: the recorder is
    called at the loop's output point, after the forces at ``state.x`` (solver.simulation),
    where they are those of state.x (what ``element_stresses`` would recompute, to the bit).
    """
    from mpfem.material.base import J2

    geo, tab, x = model.geometry, model.tables, state.x
    part = model.topology.elem_part
    volume = current_volumes(model, state)
    sums = ParticleSums(len(model.parts))
    stress = eqps = None
    for g, sv in zip(model.groups, state.statevars):
        if g.model == "j2":
            sums.add_j2(g.elem_start, g.elem_stop, x, geo.tets, part, volume, geo.volume0, sv, J2.eqps_slot,
                        (tab.elem_mat, tab.mat_K), state.pressure if g.nodal_pressure else None)
        else:
            if stress is None:
                stress, eqps = element_stresses(model, state)
            sums.add_elements(g.elem_start, g.elem_stop, x, geo.tets, part, volume, stress, eqps)
    return sums.measures()


class ParticleRecorder:
    """Per-particle rows and surface snapshots of a compaction run (see the module docstring)."""

    def __init__(self, test, model, terms, density_step: float = SNAPSHOT_DENSITY_STEP):
        self.test = test
        self.model = model
        self.contact = next((t for t in terms if hasattr(t, "particle_pairs")), None)
        self.n_parts = len(model.parts)
        self.density_step = float(density_step)
        self.surface_nodes = np.unique(model.surface_triangles)
        self.rows: dict[str, list] = {k: [] for k in PARTICLE_QUANTITIES}
        self.rows["surface_area"] = []
        self.snapshots: list[dict] = []
        self._last_rd = -math.inf
        self.cell_volumes: list[float] = []  # mm^3, per row (the per-material volume fractions)
        self.labels = [p.material for p in test.packing.particles]  # None: unlabelled (one material)

    #: the key of this recorder's state in a checkpoint (``Simulation.observers``)
    name = "particles"

    def checkpoint_state(self) -> dict:
        """The rows and snapshots so far, as arrays: a resumed run keeps its whole history."""
        return {"rows": {k: np.asarray(rows, dtype=np.float64) for k, rows in self.rows.items()},
                "cell_volumes": np.asarray(self.cell_volumes, dtype=np.float64),
                "last_density": self._last_rd, "snapshots": list(self.snapshots)}

    def restore_state(self, saved: dict) -> None:
        self.rows = {k: list(np.asarray(saved["rows"][k])) for k in self.rows}
        self.cell_volumes = [float(v) for v in np.asarray(saved["cell_volumes"])]
        self._last_rd = float(saved["last_density"])
        self.snapshots = [dict(s) for s in saved["snapshots"]]

    def pairs(self, state) -> dict:
        if self.contact is None:
            empty = np.zeros(0)
            return {"part_a": empty.astype(np.int64), "part_b": empty.astype(np.int64),
                    "force": np.zeros((0, 3)), "normal_force": empty, "area": empty}
        return self.contact.particle_pairs(self.model, state)

    def record(self, state) -> None:
        """One history row (called from the run's progress hook)."""
        model, P = self.model, self.n_parts
        pm = state_particle_measures(model, state)
        pairs = self.pairs(state)
        cm = contact_measures(pairs["part_a"], pairs["part_b"], pairs["normal_force"], pairs["area"], P)
        row = {**pm, **cm}
        for k in PARTICLE_QUANTITIES:
            self.rows[k].append(np.asarray(row[k]))
        self.rows["surface_area"].append(surface_areas(state.x, model.surface_triangles, model.surface_part, P))
        self.cell_volumes.append(float(np.prod(self.test.edge_lengths(state))))
        rd = self.test.solid_volume / self.cell_volumes[-1]
        if abs(rd - self._last_rd) >= self.density_step * (1.0 - DENSITY_STEP_SLACK):
            self.snapshot(state, pairs)
            self._last_rd = rd

    def snapshot(self, state, pairs=None) -> None:
        model = self.model
        stress, eqps = element_stresses(model, state)
        if pairs is None:
            pairs = self.pairs(state)
        owner = model.surface_owner
        fields = {"von_mises": von_mises(stress[owner]), "pressure": -mean_stress(stress[owner]),
                  "eqps": eqps[owner]}
        self.snapshots.append({"row": len(self.rows["volume"]) - 1, "time": state.t,
                               "x": state.x[self.surface_nodes].astype(np.float32),
                               **{k: v.astype(np.float32) for k, v in fields.items()},
                               "pairs": {k: np.asarray(v) for k, v in pairs.items()}})

    def finish(self, state) -> None:
        """Make sure the final state (the last history row) has a snapshot."""
        if self.rows["volume"] and (not self.snapshots or self.snapshots[-1]["row"] != len(self.rows["volume"]) - 1):
            self.snapshot(state)

    def history(self, n_rows: int) -> dict:
        """/history/particles: (n_rows, P) arrays ((n_rows, P, 3) for the centroid); rows a
        resumed run did not record (a checkpoint without the recorder's state) are NaN."""
        out = {}
        for k, rows in self.rows.items():
            a = np.asarray(rows, dtype=np.float64)
            if a.shape[0] < n_rows:
                pad = np.full((n_rows - a.shape[0],) + a.shape[1:], np.nan)
                a = np.concatenate([pad, a])
            out[k] = a
        return out

    def summary(self) -> dict:
        if not self.rows["coordination"]:
            return {}
        z = self.rows["coordination"][-1]
        fraction = float(self.rows["contact_area"][-1].sum() / self.rows["surface_area"][-1].sum())
        out = {"mean_coordination_final": float(z.mean()), "contact_area_fraction_final": fraction}
        if any(label is not None for label in self.labels):
            out["materials"] = self.material_summary()
        return out

    # -- per material (a mixture: the packing labels its particles) ---------------------------
    def material_history(self) -> dict:
        """{label: {quantity: (rows,)}} over the recorded rows, for a labelled packing ({}
        otherwise; unlabelled particles count as ``particle``): ``volume_fraction`` (the label's
        solid volume, the packing's particle volumes as the relative density takes them, over
        the cell volume: the fractions sum to the relative density), ``mean_stress``,
        ``von_mises``, ``equivalent_plastic_strain`` (means over its particles weighted by
        their deformed volume; MPa, MPa, -) and ``coordination`` (mean contacts per particle)."""
        if not any(label is not None for label in self.labels) or not self.rows["volume"]:
            return {}
        names = [label or "particle" for label in self.labels]
        solid = np.array([p.volume for p in self.test.packing.particles])
        cell = np.asarray(self.cell_volumes)
        volume = np.asarray(self.rows["volume"], dtype=np.float64)
        out = {}
        for name in dict.fromkeys(names):
            mask = np.array([n == name for n in names])
            w = volume[:, mask]
            rows = {"volume_fraction": solid[mask].sum() / cell}
            for k in MATERIAL_WEIGHTED:
                rows[k] = (np.asarray(self.rows[k], dtype=np.float64)[:, mask] * w).sum(axis=1) / w.sum(axis=1)
            rows["coordination"] = np.asarray(self.rows["coordination"], dtype=np.float64)[:, mask].mean(axis=1)
            out[name] = rows
        return out

    def material_summary(self) -> dict:
        """Summary ``materials``: {label: {"particles", "volume_fraction", "mean_stress_final",
        "von_mises_final", "equivalent_plastic_strain_final", "mean_coordination_final"}} at the
        last row (see ``material_history``)."""
        names = [label or "particle" for label in self.labels]
        return {name: {"particles": names.count(name), "volume_fraction": float(h["volume_fraction"][-1]),
                       **{f"{k}_final": float(h[k][-1]) for k in MATERIAL_WEIGHTED},
                       "mean_coordination_final": float(h["coordination"][-1])}
                for name, h in self.material_history().items()}

    def write(self, folder: Path, h5_path: Path, macro: dict) -> dict:
        """Append /history/particles, /mesh and /snapshots to ``h5_path``; write particles.csv
        and coordination.png into ``folder``. Returns the files written."""
        import h5py

        n_rows = int(np.asarray(macro["relative_density"]).shape[0])
        history = self.history(n_rows)
        offset = n_rows - len(self.rows["volume"])
        model = self.model
        local = np.searchsorted(self.surface_nodes, model.surface_triangles)
        with h5py.File(h5_path, "a") as f:
            g = f.require_group("history").require_group("particles")
            for k, v in history.items():
                g.create_dataset(k, data=v)
            for name, rows in self.material_history().items():  # /history/materials/<label>/<quantity>
                mg = f.require_group("history").require_group("materials").require_group(name)
                for k, v in rows.items():
                    mg.create_dataset(k, data=np.concatenate([np.full(offset, np.nan), v]))
            mesh = f.require_group("mesh")
            mesh.create_dataset("surface_nodes", data=self.surface_nodes)
            mesh.create_dataset("surface_triangles", data=local.astype(np.int32))
            mesh.create_dataset("surface_part", data=model.surface_part.astype(np.int32))
            mesh.create_dataset("part_names", data=np.array([p.name for p in model.parts], dtype="S"))
            mesh.attrs["box_min"] = self.test.box_min
            snaps = f.require_group("snapshots")
            for k, s in enumerate(self.snapshots):
                sg = snaps.require_group(f"{k:04d}")
                sg.attrs["row"] = s["row"] + offset
                sg.attrs["time"] = s["time"]
                for name in ("x",) + SNAPSHOT_FIELDS:
                    sg.create_dataset(name, data=s[name], compression="gzip", compression_opts=1)
                pg = sg.require_group("pairs")
                for name, v in s["pairs"].items():
                    pg.create_dataset(name, data=v)
        files = {"particles_csv": self.write_csv(folder / "particles.csv", history, macro, offset)}
        files["plot_coordination"] = plot_coordination(history, macro, folder / "coordination.png")
        return files

    def write_csv(self, path: Path, history: dict, macro: dict, offset: int) -> Path:
        """particles.csv: one row per particle at every snapshot (relative densities about
        SNAPSHOT_DENSITY_STEP apart, and the final state)."""
        rd = np.asarray(macro["relative_density"])
        with open(path, "w") as f:
            f.write(",".join(CSV_COLUMNS) + "\n")
            for s in self.snapshots:
                r = s["row"] + offset
                for p in range(self.n_parts):
                    values = [s["time"], rd[r], *history["centroid"][r, p], *(history[k][r, p] for k in CSV_COLUMNS[7:])]
                    f.write(f"{r},{p}," + ",".join(f"{float(v):.6g}" for v in values) + "\n")
        return path


def plot_coordination(history: dict, macro: dict, path: Path) -> Path:
    """coordination.png: mean coordination number and contact area fraction (total contact
    area over total particle surface area) against relative density."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    recorded = np.isfinite(history["coordination"]).all(axis=1)  # a resumed run lacks the first rows
    rd = np.asarray(macro["relative_density"])[recorded]
    z = history["coordination"][recorded].mean(axis=1)
    frac = history["contact_area"][recorded].sum(axis=1) / history["surface_area"][recorded].sum(axis=1)
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(rd, z, color="C0")
    ax.set_xlabel("relative density")
    ax.set_ylabel("mean coordination number", color="C0")
    ax2 = ax.twinx()
    ax2.plot(rd, frac, color="C1")
    ax2.set_ylabel("contact area fraction", color="C1")
    ax.set_title("coordination and contact area")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def format_materials(materials: dict) -> str:
    """The summary's ``materials`` as one line per label (what ``mpfem compact`` prints)."""
    lines = ["per material (final state; stresses volume-weighted over the particles, tension positive):"]
    for name, m in materials.items():
        lines.append(f"  {name}: {m['particles']} particles, volume fraction {m['volume_fraction']:.4f}, "
                     f"mean stress {m['mean_stress_final']:.4g} MPa, von Mises {m['von_mises_final']:.4g} MPa, "
                     f"eqps {m['equivalent_plastic_strain_final']:.4g}, coordination "
                     f"{m['mean_coordination_final']:.3g}")
    return "\n".join(lines)
