"""The chapter examples and the tour notebook run in their reduced (quick) mode and reproduce the
figures they print as checks. Each test states its tolerance; measured values (quick mode, busy
2-core machine) are in docs/examples.md.

The examples are imported from ``examples/`` by path (they are scripts, not a package); the
notebook's code cells are executed in order with ``exec`` (nbformat/nbclient are not
dependencies of mpfem), in a temporary working folder.
"""

import importlib.util
import json
import sys
from pathlib import Path

import pytest


EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
NOTEBOOK = EXAMPLES / "notebooks" / "tour.ipynb"


def _load(name):
    spec = importlib.util.spec_from_file_location(f"mpfem_example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_ch3_single_particle(tmp_path):
    """Calibrated E within 5 % of the 1500 MPa that made the curve (measured 0.3 %); sigma_y within
    3 % of eq. 3-6 at the true 12 N break force; the elastic FE force at 0.09 mm within 5 % of Hertz
    with the finite-sphere term (measured 1.1 % at a 0.04 mm contact mesh); elastic-plastic softer;
    first yield within a factor 2 of the Hertz estimate; energy balance below 1 %."""
    fig = _load("ch3_single_particle").main(quick=True, out_dir=tmp_path)
    assert fig["all_ok"], fig["checks"]
    assert abs(fig["E"] / 1500.0 - 1.0) < 0.05
    assert abs(fig["sigma_y"] / fig["sigma_y_expected"] - 1.0) < 0.03
    assert abs(fig["break_force"] - 12.0) < 0.5
    assert abs(fig["fe_elastic_force"] / fig["reference_force"] - 1.0) < 0.05
    assert 0.3 < fig["plastic_elastic_ratio"] < 0.98
    assert 0.5 < fig["yield_onset_fe"] / fig["yield_onset_hertz"] < 2.0
    assert fig["energy_balance_error"] < 0.01
    assert Path(fig["plot"]).is_file()


def test_ch4_die_analysis(tmp_path):
    """Janssen-Walker mean within 0.5 % of the true mean axial stress, wall friction within 3 % of
    0.15, shear line to 1e-9, cap eccentricity (median) within 1 % of 0.6, p_b within 3 %."""
    fig = _load("ch4_die_analysis").main(quick=True, out_dir=tmp_path)
    assert fig["all_ok"], fig["checks"]
    assert fig["jw_rel_error"] < 0.005
    assert abs(fig["friction"] / 0.15 - 1.0) < 0.03
    assert abs(fig["cohesion"] - 1.0) < 1e-9 and abs(fig["tan_beta"] - 1.2) < 1e-9
    assert abs(fig["eccentricity"] / 0.6 - 1.0) < 0.01
    assert fig["p_b_rel_error"] < 0.03 and fig["relative_density_rel_error"] < 0.005
    assert Path(fig["plot"]).is_file()


def test_ch5_ct_to_mesh(tmp_path):
    """Six granules in, six particles out; volumes within 5 % (measured 2 %), centroids within a
    voxel; every mesh valid; an STL per particle and a packing file that reads back."""
    from mpfem.mesh.packing_io import read_packing

    fig = _load("ch5_ct_to_mesh").main(quick=True, out_dir=tmp_path)
    assert fig["all_ok"], fig["checks"]
    assert fig["particles"] == fig["granules"] == 6
    assert fig["max_volume_error"] < 0.05 and fig["max_centroid_error"] < fig["voxel"]
    assert fig["min_radius_ratio"] > 0.05 and fig["stl_files"] == 6
    assert read_packing(fig["packing"]).n_particles == 6
    assert all(Path(p).is_file() for p in fig["plots"]) and Path(fig["table"]).is_file()


def test_ch6_closed_die(tmp_path):
    """The default packing reaches its target relative density (0.55 quick) with energy balance
    below 2 % (measured 0.03 %), no inverted element, lateral stress below axial, ParaView fields."""
    fig = _load("ch6_closed_die").main(quick=True, out_dir=tmp_path)
    assert fig["all_ok"], fig["checks"]
    assert abs(fig["relative_density_final"] - fig["target"]) < 0.002
    assert fig["energy_balance_error"] < 0.02
    assert fig["min_element_quality"] > 0.0
    assert 0.0 < fig["lateral_stress_final"] < fig["axial_stress_final"]
    assert Path(fig["fields"]).is_file() and fig["vtu_files"] >= 2
    assert (tmp_path / "summary.json").is_file() and (tmp_path / "curve.csv").is_file()


def test_ch7_constitutive_law(tmp_path):
    """Thesis data (when the shared file is present): free fit RMS radial error below 5 %
    (documented 1.43 %), the printed set above 20 % (59 %); campaign table of 7 paths: fit RMS below
    10 % with bounded semi-axes."""
    module = _load("ch7_constitutive_law")
    fig = module.main(quick=True, out_dir=tmp_path)
    assert fig["all_ok"], fig["checks"]
    if fig["thesis_data"] is not None:
        assert fig["thesis_rms"] < 0.05
        assert fig["printed_rms"] > 0.20
        assert abs(fig["thesis_closed_die_ratio"] - 1.2) < 1e-6
    assert len(fig["campaign_paths"]) == 7 and min(fig["campaign_paths"].values()) >= 3
    assert fig["campaign_rms"] < 0.10
    assert all(Path(p).is_file() for p in fig["plots"])


def test_ch7_without_the_thesis_data_skips_that_part(tmp_path, monkeypatch, capsys):
    """No shared data file: a printed note, no thesis checks, the campaign part still checked."""
    module = _load("ch7_constitutive_law")
    monkeypatch.setattr(module, "shared_data_file", lambda *a, **k: None)
    fig = module.main(quick=True, out_dir=tmp_path)
    assert "not found" in capsys.readouterr().out
    assert fig["thesis_data"] is None and "thesis_fit" not in fig["checks"]
    assert fig["all_ok"] and fig["campaign_rms"] < 0.10


def test_shared_data_is_found_by_environment_then_shared_folder_then_shipped_copy(tmp_path, monkeypatch):
    """Lookup order: $MPFEM_SHARED_DATA, ../shared/data, the copy shipped with mpfem (thesis
    table only); another file that is nowhere is None."""
    sys.path.insert(0, str(EXAMPLES))
    import _common

    from mpfem.post import thesis_appendix_path

    monkeypatch.setattr(_common, "REPO_ROOT", tmp_path / "repo")
    monkeypatch.delenv(_common.SHARED_DATA_ENV, raising=False)
    assert _common.shared_data_file() == thesis_appendix_path()
    assert _common.shared_data_file("other.csv") is None
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / _common.THESIS_APPENDIX).write_text("cwd,T_ke,T_kh\n")
    monkeypatch.setenv(_common.SHARED_DATA_ENV, str(tmp_path / "data"))
    assert _common.shared_data_file() == tmp_path / "data" / _common.THESIS_APPENDIX


def _code_cells(nb_path):
    nb = json.loads(nb_path.read_text())
    return ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code"]


def test_tour_notebook_runs_top_to_bottom(tmp_path, monkeypatch):
    """Every code cell runs in order; E within 5 % of 1500 MPa, every path at its target density
    with energy balance below 2 %, the ellipse fit of three paths below 10 % RMS radial error."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPFEM_EXAMPLES_QUICK", "1")
    namespace = {"__name__": "__tour__"}
    for k, code in enumerate(_code_cells(NOTEBOOK)):
        exec(compile(code, f"tour.ipynb[cell {k}]", "exec"), namespace)
    tour = namespace["tour"]
    assert abs(tour["E"] / 1500.0 - 1.0) < 0.05
    assert tour["particles"] == 8
    assert all(abs(v - 0.75) < 0.002 for v in tour["relative_density_final"].values())
    assert tour["energy_balance_error"] < 0.02
    assert tour["table_rows"] >= 9 and tour["rms_radial_error"] < 0.10
    assert (tmp_path / "mpfem-out" / "tour" / "cocks_sinka.png").is_file()


def test_tour_script_is_the_notebook():
    """examples/notebooks/tour.py (percent format) holds the same code as the notebook."""
    script = (EXAMPLES / "notebooks" / "tour.py").read_text()
    for code in _code_cells(NOTEBOOK):
        assert code.strip() in script
    assert script.count("# %%\n") == len(_code_cells(NOTEBOOK))


def test_cocks_sinka_default_start_stays_bounded_on_a_campaign_table():
    """On a small-cell campaign table that used to drive the fit to unbounded ellipses through
    the origin (A = 1.2e6 MPa, RMS 4e-6), the semi-axes stay within 5x the data's stresses."""
    from mpfem.fit import fit_cocks_sinka, load_cocks_sinka_data

    data = load_cocks_sinka_data(Path(__file__).parent / "data" / "campaign_cwd_table_degenerate.csv")
    params, report = fit_cocks_sinka(data)
    top = float(data.cwd.max())
    scale = float(max(data.T_h.max(), data.T_e.max()))
    assert params.A(top) < 5 * scale and params.B(top) < 5 * scale  # measured: A = 1.2e6 MPa, RMS r 4e-6


def test_radial_error_vanishes_for_huge_ellipses_through_the_origin():
    """The degeneracy the bounded fit excludes, on the thesis data: a1 = c1 = K, b1 = K^1.5 gives
    RMS radial error ~ 4/K (4 % at K = 100, 4e-4 at 1e4), below the 1.43 % of the real fit."""
    sys.path.insert(0, str(EXAMPLES))
    import _common
    from mpfem.fit import CocksSinkaParameters, evaluate_cocks_sinka, load_cocks_sinka_data

    csv = _common.shared_data_file()
    if csv is None:
        pytest.skip("thesis_appendix_kirchhoff.csv not found (MPFEM_SHARED_DATA)")
    data = load_cocks_sinka_data(csv)
    rms = [evaluate_cocks_sinka(CocksSinkaParameters(a1=K, a2=0, a3=0, b1=K**1.5, b2=0, b3=0, c1=K, c2=0),
                                data).rms_radial_error for K in (1e2, 1e4)]
    assert 0.03 < rms[0] < 0.05 and rms[1] < 1e-3
