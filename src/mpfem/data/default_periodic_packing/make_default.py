"""Regenerate the embedded default periodic packing (this folder): ``python make_default.py [FOLDER]``.

50 irregular MCC-like granules, the same parameters as the wall cell's default packing
(``data/default_packing``: mean radius 0.43 mm, 10 % radius spread, 3 % roughness) in a periodic
box compressed to relative density 0.55 (``mpfem.mesh.packing.DEFAULT_PERIODIC_DENSITY``), and
tet-meshed with their surface triangles kept (320 per granule). The same command without
``periodic`` packs the same 50 granules in walls (the side-by-side cells of docs/examples.md).
Only the tet meshes are written (the surfaces are their boundaries), to keep the folder small.
"""

from __future__ import annotations

import sys
from pathlib import Path

#: Generator parameters of the shipped packing (mm where dimensional).
PARAMS = dict(n=50, radius=0.43, radius_spread=0.10, roughness=0.03, seed=0, periodic=True)


def make_default(folder: str | Path) -> Path:
    from mpfem.mesh.packing import mesh_packing, random_packing
    from mpfem.mesh.packing_io import write_packing

    generated = random_packing(**PARAMS)
    packing, _ = mesh_packing(generated, workers=2, mesh="each")
    return write_packing(packing, folder, surfaces=False)


if __name__ == "__main__":
    print(make_default(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).resolve().parent))
