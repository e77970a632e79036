"""``mpfem mesh`` and ``mpfem packing``: table and JSON output, files written, one-line refusals."""

import json

import numpy as np
import pytest

from mpfem.mesh.packing_io import read_packing
from mesh_helpers import icosphere, write_stl


def run(argv):
    from mpfem.cli import main

    return main(argv)


def test_mesh_stl_packing_json(tmp_path, capsys):
    R = 0.45
    parts = [icosphere(3, R, c) for c in ([0, 0, 0], [1.0, 0, 0])]
    v = np.vstack([p[0] for p in parts])
    f = np.vstack([parts[0][1], parts[1][1] + len(parts[0][0])])
    src = write_stl(tmp_path / "two.stl", v, f)
    assert run(["mesh", str(src), "--size", "0.1", "--out", str(tmp_path / "out"), "--json", "--workers", "1"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["particles"]) == 2
    assert set(doc["particles"][0]) >= {"id", "faces", "tets", "volume", "min_quality"}
    for p in doc["particles"]:
        # the 1280-face input is 0.9 % short of the sphere; remeshing it at h = 0.1 mm (h/R = 0.22)
        # inscribes chords that lose another ~2 % (second order, see test_mesh_meshing): 5 % bounds both
        assert p["volume"] == pytest.approx(4 / 3 * np.pi * R ** 3, rel=0.05)
        assert 0 < p["min_quality"] <= 1
    pk = read_packing(tmp_path / "out")
    assert pk.n_particles == 2 and sum(m.n_tets for m in pk.meshes()) == doc["tets"]


def test_mesh_volume_table(tmp_path, capsys):
    from mpfem.mesh.granule import random_granule
    from mpfem.mesh.synthetic import synthetic_ct

    g = [random_granule(np.random.default_rng(0), 0.4, 0.02, center=[0.6, 0.6, 0.6])]
    ct = synthetic_ct(g, [0, 0, 0], [1.2, 1.2, 1.2], 0.04, seed=0)
    np.save(tmp_path / "scan.npy", ct.volume)
    assert run(["mesh", str(tmp_path / "scan.npy"), "--voxel", "0.04", "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "1 particles" in out and "min q" in out
    assert read_packing(tmp_path / "o").particles[0].volume == pytest.approx(ct.volumes[0], rel=0.08)


def test_packing_command(tmp_path, capsys):
    assert run(["packing", "--n", "3", "--seed", "1", "--out", str(tmp_path / "p"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["particles"]) == 3 and doc["seed"] == 1
    assert read_packing(tmp_path / "p").n_particles == 3


@pytest.mark.parametrize("argv, message", [
    (["mesh", "missing.stl"], "does not exist"),
    (["mesh", "{tmp}/scan.npy"], "voxel"),
    (["mesh", "{tmp}/notes.txt"], "unknown input type"),
    (["packing", "--n", "0"], "at least one"),
])
def test_unusable_input_exits_2_with_one_line(tmp_path, capsys, argv, message):
    np.save(tmp_path / "scan.npy", np.zeros((8, 8, 8), np.uint8))
    (tmp_path / "notes.txt").write_text("hello")
    argv = [a.format(tmp=tmp_path) for a in argv]
    assert run(argv + ["--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and err[0].startswith("mpfem: error:")
