"""Field output for ParaView: one VTU file per output (meshio) and a PVD collection.

Point data: displacement (mm), velocity (mm/s). Cell data: part id, von Mises stress (MPa,
Cauchy), mean stress (MPa), equivalent plastic strain (J2 parts; 0 elsewhere).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


class FieldWriter:
    def __init__(self, folder: str | Path, model):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.model = model
        self.entries: list[tuple[float, str]] = []

    def cell_fields(self, state) -> dict[str, np.ndarray]:
        model = self.model
        m = model.n_elements
        vm = np.zeros(m)
        mean = np.zeros(m)
        eqps = np.zeros(m)
        p = state.x[model.tets]
        vol = np.einsum("ij,ij->i", p[:, 1] - p[:, 0], np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0])) / 6.0
        J = vol / model.volume0
        for g, sv in zip(model.groups, state.statevars):
            sl = slice(g.elem_start, g.elem_stop)
            if sv is not None:
                s = sv[:, :6]
                ss = np.sum(s[:, :3] ** 2, axis=1) + 2.0 * np.sum(s[:, 3:] ** 2, axis=1)
                vm[sl] = math.sqrt(1.5) * np.sqrt(ss) / J[sl]
                eqps[sl] = sv[:, 6]
            else:
                vm[sl] = _elastic_von_mises(model, state, sl, J[sl])
            Kb = model.mat_K[model.elem_mat[sl]]
            mean[sl] = Kb * np.log(np.clip(J[sl], 1e-300, None)) / J[sl]
        return {"part": model.elem_part.astype(np.float64), "von_mises": vm, "mean_stress": mean,
                "equivalent_plastic_strain": eqps}

    def write(self, state) -> Path:
        import meshio

        model = self.model
        cells = self.cell_fields(state)
        mesh = meshio.Mesh(state.x, [("tetra", model.tets)],
                           point_data={"displacement": state.x - model.X, "velocity": state.v},
                           cell_data={k: [v] for k, v in cells.items()})
        name = f"fields_{len(self.entries):05d}.vtu"
        meshio.write(self.folder / name, mesh)
        self.entries.append((state.t, name))
        self._write_pvd()
        return self.folder / name

    def _write_pvd(self) -> None:
        rows = "\n".join(f'    <DataSet timestep="{t:.9e}" part="0" file="{f}"/>' for t, f in self.entries)
        (self.folder / "fields.pvd").write_text(
            '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
            f"{rows}\n  </Collection>\n</VTKFile>\n")

    def close(self) -> None:
        if self.entries:
            self._write_pvd()


def _elastic_von_mises(model, state, sl, J):
    tets = model.tets[sl]
    p = state.x[tets]
    D = np.transpose(p[:, 1:] - p[:, :1], (0, 2, 1))
    F = D @ model.dref_inv[sl].reshape(-1, 3, 3)
    b = F @ np.transpose(F, (0, 2, 1))
    mu = model.mat_mu[model.elem_mat[sl]]
    dev = b - np.trace(b, axis1=1, axis2=2)[:, None, None] / 3.0 * np.eye(3)
    s = (mu * J ** (-5.0 / 3.0))[:, None, None] * dev
    return np.sqrt(1.5 * np.einsum("ijk,ijk->i", s, s))
