"""Regenerate the embedded default packing (this folder): ``python make_default.py [FOLDER]``.

27 irregular MCC-like granules (mean radius 0.43 mm, 10 % radius spread, 3 % roughness) compressed
into a box of about 2.75 mm (the thesis's unit cell is 2.64 x 2.76 x 3.12 mm) and tet-meshed with
their surface triangles kept (320 per granule). The seed below was picked, among seeds 0-7, as the
densest; the packing itself is deterministic given these parameters.
"""

from __future__ import annotations

import sys
from pathlib import Path

#: Generator parameters of the shipped packing (mm where dimensional).
PARAMS = dict(n=27, radius=0.43, radius_spread=0.10, roughness=0.03, seed=6)


def make_default(folder: str | Path) -> Path:
    from mpfem.mesh.packing import mesh_packing, random_packing
    from mpfem.mesh.packing_io import write_packing

    generated = random_packing(**PARAMS)
    packing, _ = mesh_packing(generated, workers=2, mesh="each")
    return write_packing(packing, folder)


if __name__ == "__main__":
    print(make_default(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).resolve().parent))
