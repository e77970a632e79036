"""``mpfem export inp``: the deck parses (nodes, C3D4 elements, *PLASTIC rows), and ccx accepts
it when ccx is installed."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from mpfem.cli import main
from mpfem.io.inp import DeckPart, read_deck_summary, write_deck

SCENE = """
[material.mcc]
model = "j2"
E = 1500.0
nu = 0.35
density = 1.48e-9
hardening = [[0.0, 45.0], [0.2, 60.0], [0.5, 100.0]]

[material.steel]
model = "elastic"
E = 210000.0
nu = 0.3
density = 7.8e-9

[[part]]
name = "cube"
material = "mcc"
box = { lengths = [1.0, 1.0, 1.0], divisions = [3, 3, 3] }

[[part]]
name = "plate"
material = "steel"
element = "tet4"
box = { lengths = [1.0, 1.0, 0.2], divisions = [2, 2, 1], origin = [2.0, 0.0, 0.0] }

[[wall]]
name = "top"
point = [0.0, 0.0, 1.0]
normal = [0.0, 0.0, -1.0]
displacement = { direction = [0.0, 0.0, -1.0], total = 0.01 }
parts = ["cube"]

[[wall]]
name = "bottom"
point = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 1.0]

[solver]
duration = 2.0e-7
dt = 2.0e-8
"""

#: Nodes and tets of the scene: a 3x3x3 and a 2x2x1 Kuhn box (6 tets per cube).
NODES = 4**3 + 3 * 3 * 2
TETS = 6 * (27 + 4)


@pytest.fixture
def scene_file(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(SCENE)
    return path


def test_export_deck_counts_and_plastic_table(scene_file, tmp_path, capsys):
    out = tmp_path / "deck.inp"
    assert main(["export", "inp", str(scene_file), str(out)]) == 0
    assert "C3D4" in capsys.readouterr().out
    s = read_deck_summary(out)
    assert s["nodes"] == NODES
    assert s["elements"] == TETS
    assert list(s["plastic_rows"].values()) == [3]  # the J2 table; the elastic plate has none
    text = out.read_text()
    assert "*DYNAMIC, EXPLICIT" in text and "*AMPLITUDE" in text and "*BOUNDARY" in text


def test_rigid_walls_add_reference_and_corner_nodes(scene_file, tmp_path):
    out = tmp_path / "rigid.inp"
    assert main(["export", "inp", str(scene_file), str(out), "--walls", "rigid"]) == 0
    s = read_deck_summary(out)
    assert s["nodes"] == NODES + 2 * 5  # 4 corners + 1 reference node per wall
    assert s["elements"] == TETS
    text = out.read_text()
    assert text.count("*RIGID BODY") == 2 and "*CONTACT PAIR" in text


def test_extrapolated_hardening_adds_a_row(tmp_path):
    from mpfem.material.base import J2
    from mpfem.mesh.primitives import box

    m = box((1.0, 1.0, 1.0), (1, 1, 1))
    mat = J2(1500.0, 0.35, 1.48e-9, hardening=((0.0, 45.0), (0.5, 100.0)), beyond_table="extrapolate")
    path = tmp_path / "x.inp"
    write_deck(path, [DeckPart("c", m.points, m.tets, mat)], dt=1e-8, duration=1e-7)
    rows = read_deck_summary(path)["plastic_rows"]
    assert list(rows.values()) == [3]
    lines = path.read_text().splitlines()
    i = lines.index("*PLASTIC")
    sig, eps = (float(v) for v in lines[i + 3].split(","))
    assert sig == pytest.approx(100.0 + 110.0 * (eps - 0.5))


@pytest.mark.skipif(shutil.which("ccx") is None, reason="ccx not installed (apt-get install calculix-ccx)")
def test_ccx_accepts_the_deck(scene_file, tmp_path):
    out = tmp_path / "deck.inp"
    assert main(["export", "inp", str(scene_file), str(out)]) == 0
    proc = subprocess.run(["ccx", "-i", "deck"], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stdout[-2000:]
    assert "*ERROR" not in proc.stdout
    dat = (tmp_path / "deck.dat").read_text()
    assert "displacements" in dat
    u = np.array([float(v) for v in dat.strip().splitlines()[-1].split()[1:]])
    assert np.all(np.isfinite(u))
