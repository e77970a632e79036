"""`mpfem compact` and `mpfem campaign` on a tiny cell (one elastic-plastic cube)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from mpfem.errors import InputError
from mpfem.mesh.packing_io import write_packing

from .test_compaction import cube_cell


@pytest.fixture(scope="module")
def cube_packing(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cube")
    write_packing(cube_cell(divisions=2), folder)
    return folder


def test_compact_json_reports_the_documented_keys(cube_packing, tmp_path):
    """`mpfem compact --json` prints the summary with the curve; the output folder holds the
    history, the curve, the summary and the plots."""
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "mpfem", "compact", "--packing", str(cube_packing),
                           "--to-strain", "0.02", "--duration", "2e-5", "--out", str(out), "--json"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    for key in ("relative_density_initial", "relative_density_final", "energy_balance_error", "max_ke_ie_ratio",
                "elements", "nodes", "particles", "steps", "dt", "added_mass_fraction", "wall_s", "curve"):
        assert key in s, key
    assert s["particles"] == 1
    # the cube fills its box: the density follows the axial strain exactly, rd = exp(E_a)
    assert s["relative_density_final"] == pytest.approx(np.exp(0.02), rel=1e-6)
    assert set(s["curve"][0]) == {"axial_strain", "relative_density", "axial_cauchy", "lateral_cauchy",
                                  "axial_kirchhoff", "lateral_kirchhoff"}
    for name in ("compact.h5", "curve.csv", "summary.json", "stress_density.png", "kirchhoff_path.png"):
        assert (out / name).is_file(), name


def test_compact_bad_path_exits_2_with_one_line(cube_packing):
    proc = subprocess.run([sys.executable, "-m", "mpfem", "compact", "--packing", str(cube_packing),
                           "--path", "sideways"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "--path" in proc.stderr


def test_campaign_on_a_dask_cluster_writes_the_equal_work_table_and_skips_finished_paths(cube_packing, tmp_path,
                                                                                       capsys):
    """Two paths on a dask LocalCluster (the same code path as a real cluster): both complete,
    the equal complementary-work table has one row per (level, path) reached, and a rerun
    skips both paths."""
    from dask.distributed import LocalCluster

    from mpfem.cli import main

    out = tmp_path / "campaign"
    argv = ["campaign", "--packing", str(cube_packing), "--paths", "closed-die,iso", "--to-strain", "0.2",
            "--duration", "4e-5", "--levels", "0.5,1", "--out", str(out), "--json"]
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        assert main(argv + ["--scheduler", cluster.scheduler_address]) == 0
    rows = (out / "cwd_table.csv").read_text().strip().splitlines()
    assert rows[0] == "cwd_level,test,cwd,density,T_ke,T_kh,sigma_e,sigma_h"
    assert {r.split(",")[1] for r in rows[1:]} == {"Closed die", "Iso"}
    capsys.readouterr()
    assert main(argv) == 0  # local processes; nothing left to run
    report = json.loads(capsys.readouterr().out)
    assert [r["status"] for r in report["paths"]] == ["skipped", "skipped"]
    for name in ("closed_die", "iso"):
        assert json.loads((out / name / "summary.json").read_text())["status"] == "completed"


@pytest.mark.slow
def test_campaign_path_continues_from_its_checkpoint(cube_packing, tmp_path):
    """An interrupted campaign path (its checkpoint left, no summary) continues from the
    checkpoint when the campaign runs again, and ends in the same state, bit for bit, as the
    uninterrupted run (the solver's checkpoint/resume is exact, tests/solver)."""
    from mpfem.compaction.campaign import resumable, run_path
    from mpfem.compaction.cell import CompactionSpec
    from mpfem.io.checkpoint import CHECKPOINT_FILE

    spec = CompactionSpec(packing=str(cube_packing), path="closed-die", to_strain=0.05, duration=2e-5,
                          checkpoint_every=50)
    folder = tmp_path / "closed_die"
    whole = run_path(spec.to_json(), str(folder))
    assert resumable(folder)  # the last checkpoint stays beside the finished run
    from mpfem.compaction.campaign import checkpoint_measures, write_table
    from mpfem.io.history import read_history

    full = read_history(folder / "compact.h5")[0]["macro"]
    for name in ("summary.json", "compact.h5"):
        (folder / name).unlink()
    # --partial: the checkpoint's measures are the first rows of the finished run's, bit for bit
    part = checkpoint_measures(folder)
    k = part["relative_density"].size
    assert 1 < k < full["relative_density"].size
    for key in ("relative_density", "complementary_work", "T_e", "T_h"):
        assert np.array_equal(part[key], np.asarray(full[key])[:k]), key
    table, report = write_table(tmp_path, ["Closed die"], [0.01], partial=True)
    assert report[0]["status"] == "checkpoint" and table.is_file()
    again = run_path(spec.to_json(), str(folder))
    assert again["steps"] == whole["steps"] and (folder / CHECKPOINT_FILE).is_file()
    assert again["axial_stress_final"] == whole["axial_stress_final"]
    assert again["relative_density_final"] == whole["relative_density_final"]
    # the rerun did start from the checkpoint: one of another specification is refused
    (folder / "summary.json").unlink()
    with pytest.raises(InputError, match="another run"):
        run_path(CompactionSpec(packing=str(cube_packing), path="closed-die", to_strain=0.06, duration=2e-5,
                                checkpoint_every=50).to_json(), str(folder))


def _datasets(path):
    import h5py

    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    return out


def test_resume_on_another_thread_count_gives_the_same_bits(cube_packing, tmp_path):
    """A run resumed from its checkpoint with ``--threads 2`` ends with the same history, bit for
    bit, as the run uninterrupted on one thread (the solver's bits do not depend on the thread
    count: tests/solver/test_thread_invariance.py), so a long run may continue on more cores;
    any option that defines the run, given with ``--resume``, is refused with one line (exit 2)
    instead of being ignored."""
    import shutil

    from mpfem.io.checkpoint import CHECKPOINT_FILE

    def compact(*argv):
        return subprocess.run([sys.executable, "-m", "mpfem", "compact", *argv, "--quiet", "--json"],
                              capture_output=True, text=True, timeout=600)

    whole = tmp_path / "whole"
    proc = compact("--packing", str(cube_packing), "--to-strain", "0.02", "--duration", "2e-5",
                   "--checkpoint-every", "70", "--threads", "1", "--out", str(whole))
    assert proc.returncode == 0, proc.stderr
    import h5py

    with h5py.File(whole / CHECKPOINT_FILE, "r") as f:  # the resumed run has steps left to take
        assert json.loads(f["mpfem_checkpoint/state/loop"].attrs["scalars"])["last_checkpoint"] < json.loads(
            proc.stdout)["steps"]
    resumed = tmp_path / "resumed"
    resumed.mkdir()
    for name in ("compaction.json", CHECKPOINT_FILE):
        shutil.copy(whole / name, resumed / name)
    proc = compact("--resume", str(resumed), "--threads", "2")
    assert proc.returncode == 0, proc.stderr
    a, b = _datasets(whole / "compact.h5"), _datasets(resumed / "compact.h5")
    assert a.keys() == b.keys()
    def same(x, y):
        x, y = np.asarray(x), np.asarray(y)
        return np.array_equal(x, y, equal_nan=x.dtype.kind == "f")

    differ = [k for k in a if not same(a[k], b[k])]
    assert all("wall" in k for k in differ), differ  # wall-clock times only
    proc = compact("--resume", str(resumed), "--to-density", "0.9")
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "--to-density" in proc.stderr
