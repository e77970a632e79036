"""``mpfem study compaction``: the bookkeeping on synthetic runs (error against each knob's most
accurate run, the first-order combination, the recommendation rule), and one real --quick study
(slow)."""

import json
import subprocess
import sys

import pytest

from mpfem.study import compaction as sc

DEFAULTS = {"mesh_size": sc.SHIPPED, "target_dt": 2e-7, "penalty_scale": 1.0, "loading_time": 1.5e-3}
LEVELS = {"mesh_size": (sc.SHIPPED, 0.1), "target_dt": (4e-7, 2e-7, 1e-7), "penalty_scale": (0.5, 1.0, 3.0),
          "loading_time": (1.5e-3, 3e-3)}


def sigma(scale, reached=0.9):
    """A stress-density table, every value ``scale`` times a base curve (MPa)."""
    base = {"0.6": 2.0, "0.7": 8.0, "0.8": 25.0, "0.9": 70.0}
    return {k: (v * scale if float(k) <= reached else None) for k, v in base.items()}


def synthetic_runs():
    """Defaults 1 % off the mesh reference, 3 % off the penalty reference; the coarse target dt
    costs half and is 0.5 % off the finest; the soft penalty is 10 % off."""
    ref = 1.0
    runs = {("defaults", None): {"wall_s": 100.0, "steps": 1000, "sigma_a": sigma(ref)},
            ("mesh_size", 0.1): {"wall_s": 400.0, "steps": 2000, "sigma_a": sigma(ref / 1.01)},
            ("target_dt", 4e-7): {"wall_s": 50.0, "steps": 500, "sigma_a": sigma(ref * 1.005)},
            ("target_dt", 1e-7): {"wall_s": 200.0, "steps": 2000, "sigma_a": sigma(ref)},
            ("penalty_scale", 0.5): {"wall_s": 70.0, "steps": 700, "sigma_a": sigma(ref * 0.9 / 0.97)},
            ("penalty_scale", 3.0): {"wall_s": 170.0, "steps": 1700, "sigma_a": sigma(ref / 0.97)},
            ("loading_time", 3e-3): {"wall_s": 200.0, "steps": 2000, "sigma_a": sigma(ref)}}
    return runs


def test_rows_carry_the_error_against_each_knobs_most_accurate_run():
    rows = sc.tabulate(synthetic_runs(), LEVELS, DEFAULTS)
    assert len(rows) == 10
    by = {(r["knob"], r["value"]): r for r in rows}
    assert set(rows[0]) == {"knob", "value", "wall_s", "steps", "sigma_a", "max_rel_error"}
    assert by[("mesh_size", 0.1)]["max_rel_error"] == 0.0
    assert by[("mesh_size", sc.SHIPPED)]["max_rel_error"] == pytest.approx(0.01)
    assert by[("target_dt", 4e-7)]["max_rel_error"] == pytest.approx(0.005)
    assert by[("target_dt", 2e-7)]["max_rel_error"] == pytest.approx(0.0)
    assert by[("penalty_scale", 1.0)]["max_rel_error"] == pytest.approx(0.03)
    assert by[("penalty_scale", 0.5)]["max_rel_error"] == pytest.approx(0.10)
    # the defaults' run appears under every knob's default level, with the same cost
    assert by[("loading_time", 1.5e-3)]["wall_s"] == by[("penalty_scale", 1.0)]["wall_s"] == 100.0


def test_recommendation_is_the_cheapest_setting_within_two_percent():
    """Defaults: 1 % (mesh) + 3 % (penalty) = 4 %, over 2 %. Within 2 % one must stiffen the
    penalty (3 % -> 0); then the coarse target dt (0.5 %) with the shipped mesh (1 %) is 1.5 %,
    at 100 * 0.5 * 1.7 = 85 s."""
    rows = sc.tabulate(synthetic_runs(), LEVELS, DEFAULTS)
    recommended, defaults = sc.recommend(rows, DEFAULTS, tolerance=0.02)
    assert defaults["setting"] == DEFAULTS
    assert defaults["max_rel_error"] == pytest.approx(0.04)
    assert defaults["wall_s"] == pytest.approx(100.0)
    assert recommended["setting"] == {"mesh_size": sc.SHIPPED, "target_dt": 4e-7, "penalty_scale": 3.0,
                                      "loading_time": 1.5e-3}
    assert recommended["max_rel_error"] == pytest.approx(0.015)
    assert recommended["wall_s"] == pytest.approx(85.0)
    assert set(recommended) == {"setting", "max_rel_error", "wall_s"}


def test_quick_runs_have_no_stress_above_their_final_density():
    runs = {k: {**v, "sigma_a": {d: (s if float(d) <= 0.7 else None) for d, s in v["sigma_a"].items()}}
            for k, v in synthetic_runs().items()}
    rows = sc.tabulate(runs, LEVELS, DEFAULTS)
    assert all(r["sigma_a"]["0.8"] is None and r["sigma_a"]["0.9"] is None for r in rows)
    _, defaults = sc.recommend(rows, DEFAULTS)
    assert defaults["max_rel_error"] == pytest.approx(0.04)


def test_stress_is_read_only_at_densities_the_run_reached():
    import numpy as np

    rho = np.linspace(0.45, 0.7, 51)
    table = sc.stress_at(rho, 100.0 * (rho - 0.45))
    assert table["0.6"] == pytest.approx(15.0)
    assert table["0.7"] == pytest.approx(25.0)
    assert table["0.8"] is None and table["0.9"] is None


@pytest.mark.slow
def test_quick_study_from_the_command_line(tmp_path):
    """The real ``mpfem study compaction --quick --json`` (7 runs to relative density 0.7, a few
    minutes on 2 cores): the printed keys, and every knob's reference row with zero error."""
    out = subprocess.run([sys.executable, "-m", "mpfem", "study", "compaction", "--quick", "--json",
                          "--out", str(tmp_path)], capture_output=True, text=True, check=True)
    study = json.loads(out.stdout)
    assert set(study) == {"rows", "recommended", "defaults"}
    assert len(study["rows"]) == 10
    for knob, values in sc.knob_levels(quick=True).items():
        ref = [r for r in study["rows"] if r["knob"] == knob and r["value"] == values[-1]]
        assert ref[0]["max_rel_error"] == 0.0
    assert study["recommended"]["max_rel_error"] <= sc.TOLERANCE
    assert (tmp_path / "study_compaction.png").is_file()


@pytest.mark.parametrize("args, field", [(["--workers", "0"], "--workers"), (["--path", "sideways"], "--path")])
def test_bad_study_input_exits_2_before_any_run(args, field, capsys, tmp_path):
    from mpfem.cli import main

    assert main(["study", "compaction", "--quick", "--out", str(tmp_path), *args]) == 2
    assert field in capsys.readouterr().err


def test_study_runs_each_distinct_setting_once_and_writes_the_plot(monkeypatch, tmp_path):
    """The job list (defaults once, then every other level: 7 runs for 10 rows) and the outputs,
    with a stand-in for the compaction runs (a stress curve that depends on the setting)."""
    import numpy as np

    calls = []

    def fake_run(setting, to_density, path="closed-die", threads=None):
        calls.append(dict(setting))
        rho = np.linspace(0.45, to_density, 50)
        scale = 1.0 + 0.01 * setting["penalty_scale"]
        sigma = scale * 100.0 * (rho - 0.45) ** 2
        return {"wall_s": 1.0 + setting["penalty_scale"], "steps": 100, "sigma_a": sc.stress_at(rho, sigma),
                "curve": [rho.tolist(), sigma.tolist()], "summary": {}}

    monkeypatch.setattr(sc, "run_setting", fake_run)
    study = sc.run_study(quick=True, workers=1)
    assert len(calls) == 7 and calls[0] == sc.default_setting()
    assert len(study["rows"]) == 10
    by = {(r["knob"], r["value"]): r for r in study["rows"]}
    # the fake's Sigma_a is (1 + 0.01 f) x a curve: the lowest level f = 1.25 against the most
    # accurate (the last, f = 5)
    assert by[("penalty_scale", 1.25)]["max_rel_error"] == pytest.approx(1 - 1.0125 / 1.05)
    assert by[("mesh_size", sc.SHIPPED)]["max_rel_error"] == 0.0
    files = sc.write(study, sc.knob_levels(True), tmp_path)
    assert files["plot"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert set(json.loads(files["json"].read_text())) >= {"rows", "recommended", "defaults"}
