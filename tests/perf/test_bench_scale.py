"""``mpfem bench --scale`` (issue 15): options, the figures of a partial run, the target lines.
No timing is asserted (speed figures come from the benchmark scripts, docs/performance.md)."""

from __future__ import annotations

import json

import pytest

from mpfem.cli import main
from mpfem.perf import scale


@pytest.mark.parametrize("argv", [["--sizes", "0"], ["--sizes", "27,x"], ["--partial", "27"],
                                  ["--partial", "27=0"], ["--threads", "0"]])
def test_bad_scale_options_exit_2(argv, capsys):
    assert main(["bench", "--scale", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bench." in err[0]


def test_partial_default_job_reports_every_column(capsys):
    # 10 steps of the default job (27 particles): every documented figure is there, the run is
    # marked extrapolated and its projection is its per-step cost times loading time / dt
    assert main(["bench", "--scale", "--sizes", "27", "--partial", "27=10", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    (row,) = out["rows"]
    for key in ("particles", "tets", "steps", "dt", "wall_s", "cpu_s", "ns_per_element_step",
                "cpu_ns_per_element_step", "cpu_element_ns_per_element_step", "cpu_all_in_over_element",
                "cpu_contact_share", "contact_ns_per_surface_node_step", "bytes_per_element", "ke_ie",
                "steps_projected", "cpu_s_projected"):
        assert key in row, key
    assert row["particles"] == 27 and row["steps"] == 10 and row["extrapolated"] is True
    assert row["surface_nodes"] > 0 and row["bytes_per_element"] > 0
    assert 0.0 < row["cpu_contact_share"] < 1.0
    # contact's pieces are all timed (the narrow phase ran; none is negative)
    split = row["contact_split_cpu_s"]
    assert set(split) == {key for *_, key in scale.CONTACT_PIECES}
    assert split["contact_narrow"] > 0.0 and min(split.values()) >= 0.0
    assert row["steps_projected"] == pytest.approx(row["loading_time_s"] / row["dt"])
    assert row["cpu_s_projected"] == pytest.approx(row["cpu_step_s"] * row["steps_projected"])
    assert any("default job" in line and "EXTRAPOLATED" in line for line in out["targets"])


def test_regression_target_lines_say_by_how_much():
    # the rule of the printed targets (scale.target_lines), on made-up rows
    rows = [{"particles": 27, "threads": 1, "cpu_s": 20.0, "cpu_all_in_over_element": 1.2},
            {"particles": 1000, "threads": 2, "wall_s": 450.0, "all_in_over_element": 3.0}]
    lines = scale.target_lines(rows)
    assert "MISSED by 2.00x" in lines[0] and "met" in lines[1]
    assert "met" in lines[2] and "MISSED by 2.00x" in lines[3]


def test_partial_run_with_contact_mass_scaling_takes_the_target_increment(capsys):
    # --contact-mass-scaling on: mass is added to the nodes in contact so that the penalty
    # springs do not cut the increment; the run's increment is the mass-scaling target (the
    # reference: the model's target_dt), and the memory figures are there
    # (with --narrow-phase active: the option reaches the run, which reports its share of slot visits)
    assert main(["bench", "--scale", "--sizes", "27", "--partial", "27=10", "--contact-mass-scaling", "on",
                 "--narrow-phase", "active", "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["rows"]
    assert row["narrow_phase"] == "active" and 0.0 < row["narrow_phase_visits"] <= 1.0
    assert row["contact_mass_scaling"] is True
    assert row["dt"] == pytest.approx(row["target_dt"], rel=1e-12)
    assert 0 < row["build_peak_rss_bytes"] <= row["peak_rss_bytes"]
    assert row["bytes_per_element"] == pytest.approx(row["peak_rss_bytes"] / row["tets"])
