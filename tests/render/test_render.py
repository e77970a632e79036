"""Pictures of a compaction run: PNGs of the requested size that show the compact, the force
network as PNG and VTP, and the `mpfem render` command."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from PIL import Image

from mpfem.cli import main

#: A picture "shows the compact" when at least MIN_COLOUR_SHARE of its pixels are coloured (the
#: largest minus the smallest RGB channel above COLOURED, 0..255: the white background, the grey
#: panes of the 3-D axes and black text are not) in at least MIN_COLOURS distinct colours.
#: Measured: an empty 3-D axes figure has 0 and 0; the pictures of this run 11 % (a cut, half
#: the particles hidden) to 30 % in 1400 to 20000 colours; the colour bar alone is about 1.5 %.
COLOURED = 40
MIN_COLOUR_SHARE = 0.025
MIN_COLOURS = 200
#: The force network is thin segments: a lower share (measured 1.8 % at 1000x800).
MIN_NETWORK_SHARE = 0.01


def ink(path):
    """(size, share of coloured pixels, number of distinct coloured colours) of a PNG."""
    with Image.open(path) as im:
        a = np.asarray(im.convert("RGB")).astype(np.int64)
    coloured = (a.max(axis=2) - a.min(axis=2)) > COLOURED
    return (a.shape[1], a.shape[0]), float(coloured.mean()), np.unique(a[coloured], axis=0).shape[0]


def test_compact_picture_and_force_network_are_written_for_the_final_state(cluster_run):
    from mpfem.render.series import final_pictures

    folder, _, _ = cluster_run
    files = final_pictures(folder)
    size, share, colours = ink(files["picture"])
    assert size == (1000, 800)
    assert share > MIN_COLOUR_SHARE and colours > MIN_COLOURS
    size, share, colours = ink(files["force_network"])
    assert size == (1000, 800) and share > MIN_NETWORK_SHARE


def test_force_network_vtp_holds_the_touching_pairs(cluster_run):
    """The VTP parses as VTK XML PolyData with 8 points (centroids) and one line per touching
    pair of the last snapshot, as compact.h5 stores them (read here with h5py, not through the
    renderer): the same count and the same normal forces."""
    import h5py

    from mpfem.render.network import write_vtp
    from mpfem.render.run import RunPictures

    folder, _, _ = cluster_run
    with h5py.File(folder / "compact.h5") as f:
        fn_h5 = f["snapshots"][sorted(f["snapshots"])[-1]]["pairs"]["normal_force"][()]
    fn_h5 = np.sort(fn_h5[fn_h5 > 0])
    snap = RunPictures(folder).snapshot(-1)
    path = write_vtp(folder / "net.vtp", snap.centroids, snap.pairs)
    piece = ET.parse(path).getroot().find("PolyData/Piece")
    n = fn_h5.size
    assert n >= 4  # at least the four axial pairs touch
    assert piece.get("NumberOfPoints") == "8" and piece.get("NumberOfLines") == str(n)
    conn = [int(v) for v in piece.find("Lines/DataArray[@Name='connectivity']").text.split()]
    assert len(conn) == 2 * n and max(conn) == 7
    fn = [float(v) for v in piece.find("CellData/DataArray[@Name='normal_force']").text.split()]
    assert np.allclose(np.sort(fn), fn_h5, rtol=1e-6)


@pytest.mark.parametrize("field,view,cut", [("particle", "x", "y=0.5"), ("pressure", "z", None),
                                            ("eqps", "iso", "z=0.5")])
def test_render_command_writes_pictures_of_the_requested_size(cluster_run, tmp_path, field, view, cut):
    folder, _, _ = cluster_run
    out = tmp_path / "pic.png"
    argv = ["render", str(folder), "--field", field, "--view", view, "--size", "480x360", "--out", str(out)]
    assert main(argv + (["--cut", cut] if cut else [])) == 0
    size, share, colours = ink(out)
    assert size == (480, 360)
    assert share > MIN_COLOUR_SHARE and colours > MIN_COLOURS


def test_render_at_two_densities_and_the_series(cluster_run, tmp_path):
    """--at-density picks the nearest snapshots (one file each); the series has N PNGs and a GIF
    with N frames."""
    from mpfem.render.series import picture_series

    folder, result, _ = cluster_run
    rd = result.macro["relative_density"]
    targets = [float(rd[0]) + 0.02, float(rd[-1])]
    out = tmp_path / "d.png"
    assert main(["render", str(folder), "--at-density", ",".join(f"{t:.3f}" for t in targets),
                 "--size", "320x240", "--out", str(out)]) == 0
    written = sorted(tmp_path.glob("d_*.png"))
    assert len(written) == 2
    assert all(ink(p)[0] == (320, 240) for p in written)
    files = picture_series(folder, 3, size=(320, 240), out=tmp_path / "series")
    assert len(files["pictures"]) == 3
    with Image.open(files["gif"]) as gif:
        assert gif.n_frames == 3


@pytest.mark.parametrize("argv", [["--size", "big"], ["--field", "heat"], ["--view", "top"], ["--cut", "w=2"],
                                  ["--at-density", "0.99"]])
def test_render_refuses_bad_input_with_one_line(cluster_run, capsys, argv):
    folder, _, _ = cluster_run
    assert main(["render", str(folder)] + argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("mpfem: error:") and "\n" not in err


def test_render_of_a_folder_without_a_run_is_an_input_error(tmp_path, capsys):
    assert main(["render", str(tmp_path)]) == 2
    assert "compact.h5" in capsys.readouterr().err


def test_render_network_command_writes_png_and_vtp(cluster_run, tmp_path):
    folder, _, _ = cluster_run
    out = tmp_path / "net.png"
    assert main(["render", str(folder), "--network", "--view", "y", "--size", "400x300", "--out", str(out)]) == 0
    size, share, _ = ink(out)
    assert size == (400, 300) and share > MIN_NETWORK_SHARE
    assert ET.parse(out.with_suffix(".vtp")).getroot().get("type") == "PolyData"
