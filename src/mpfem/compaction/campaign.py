"""Load-path campaigns: several compaction tests on one packing, in parallel, then the table of
states at equal complementary work per unit volume (the input of the Cocks–Sinka fit).

Runs go to local processes (``concurrent.futures``) or, given a scheduler address, to a
dask.distributed cluster; both are driven through the same submit/result interface. A path
whose folder already holds a completed ``summary.json`` is not run again; one whose folder holds
a checkpoint (``--checkpoint-every``: an interrupted campaign run again with the same options)
continues from it.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from mpfem.errors import InputError

#: Complementary-work levels (MJ/m^3) of the thesis's Appendix table.
THESIS_LEVELS = (5, 10, 15, 20, 25, 30, 40, 47, 55, 60, 70)


def slug(path_name: str) -> str:
    """Folder name of a path: 'SR -1/6' -> 'sr_m1_6', 'Closed die' -> 'closed_die'."""
    s = path_name.lower().replace("-", "m").replace("/", "_").replace(".", "p")
    return re.sub(r"[^a-z0-9_]+", "_", s).strip("_")


def run_path(spec_json: str, out_dir: str) -> dict:
    """Run one path (in a worker process), from its checkpoint where ``resumable``; return the
    figures the campaign report lists."""
    from mpfem.compaction.cell import CompactionSpec, CompactionTest

    spec = CompactionSpec.from_json(spec_json)
    result = CompactionTest(spec, out_dir=out_dir).run(resume=resumable(Path(out_dir)))
    s = result.summary
    return {k: s[k] for k in ("path", "status", "relative_density_final", "axial_stress_final", "wall_s",
                              "energy_balance_error", "max_ke_ie_ratio", "steps")}


def resumable(folder: Path) -> bool:
    """The folder holds a checkpoint (of an interrupted run; resuming it checks that it was
    written by the same specification, ``InputError`` otherwise)."""
    from mpfem.io.checkpoint import CHECKPOINT_FILE

    return (folder / CHECKPOINT_FILE).is_file()


def completed(folder: Path) -> dict | None:
    f = folder / "summary.json"
    if not f.is_file():
        return None
    try:
        s = json.loads(f.read_text())
    except ValueError:
        return None
    return s if s.get("status") == "completed" and (folder / "compact.h5").is_file() else None


def _executor(workers: int, scheduler: str | None):
    if scheduler:
        try:
            from dask.distributed import Client
        except ImportError:
            raise InputError("--scheduler", "dask.distributed is not installed",
                             "pip install 'mpfem[campaign]'") from None
        return Client(scheduler)
    from mpfem.solver.threads import worker_pool

    return worker_pool(workers)  # spawned, each worker with its share of the threads


def run_campaign(args, spec_from_args) -> dict:
    from mpfem.compaction.path import THESIS_PATHS, LoadingPath

    names = list(THESIS_PATHS) if args.paths == "all" else [LoadingPath.parse(p).name for p in args.paths.split(",")]
    out = Path(args.out)
    levels = [float(v) for v in args.levels.split(",")] if getattr(args, "levels", None) else THESIS_LEVELS
    if getattr(args, "partial", False):
        table, rows = write_table(out, names, levels, partial=True)
        return {"paths": rows, "table": str(table)}
    out.mkdir(parents=True, exist_ok=True)
    jobs, rows = {}, []
    pool = None
    try:
        for name in names:
            folder = out / slug(name)
            done = completed(folder)
            if done is not None:
                rows.append({"path": name, "status": "skipped", **{k: done.get(k) for k in (
                    "relative_density_final", "axial_stress_final", "wall_s")}})
                continue
            if pool is None:
                pool = _executor(args.workers, args.scheduler)
            spec = spec_from_args(args, name)
            jobs[name] = pool.submit(run_path, spec.to_json(), str(folder))
        for name, fut in jobs.items():
            rows.append(fut.result())
    finally:
        if pool is not None:
            (pool.close if hasattr(pool, "close") and args.scheduler else pool.shutdown)()
    table = write_table(out, names, levels)
    return {"paths": rows, "table": str(table)}


def write_table(out: Path, names, levels, partial: bool = False):
    """Read every path's macroscopic history and write ``cwd_table.csv`` (thesis layout); returns
    its path. ``partial``: also the paths still running or interrupted, from their last
    checkpoint (paths with neither are left out), and returns (path, one row per path:
    ``path``, ``status`` "completed" | "checkpoint", ``relative_density_final``)."""
    from mpfem.compaction.cell import CompactionSpec
    from mpfem.io.history import read_history
    from mpfem.post import equal_work_table, write_equal_work_table

    paths, density, report = {}, None, []
    for name in names:
        folder = out / slug(name)
        if (folder / "compact.h5").is_file() and (not partial or completed(folder) is not None):
            history, _ = read_history(folder / "compact.h5")
            paths[name] = {k: np.asarray(v) for k, v in history["macro"].items()}
            status = "completed"
        elif partial and resumable(folder):
            paths[name] = checkpoint_measures(folder)
            status = "checkpoint"
        elif partial:
            continue
        else:
            raise InputError("campaign", f"{folder} holds no finished run", "run the campaign (again)")
        density = CompactionSpec.from_json((folder / "compaction.json").read_text()).density
        report.append({"path": name, "status": status,
                       "relative_density_final": float(paths[name]["relative_density"][-1])})
    if not paths:
        raise InputError("--partial", f"no path under {out} has a finished run or a checkpoint",
                         "run the campaign with --checkpoint-every N first")
    rows = equal_work_table(paths, levels, solid_density=density)
    table = write_equal_work_table(out / "cwd_table.csv", rows)
    return (table, report) if partial else table


def checkpoint_measures(folder: Path) -> dict:
    """``mpfem.post.box_measures`` of the history an interrupted path had written into its
    checkpoint (the cell's edge lengths and forces per axis, as a finished run computes them)."""
    from mpfem.compaction.cell import AXES, CompactionSpec, CompactionTest, macro_inputs
    from mpfem.io.checkpoint import read_checkpoint
    from mpfem.post import box_measures

    saved, _, _ = read_checkpoint(folder)
    records = saved["history"]["records"]
    spec = CompactionSpec.from_json((folder / "compaction.json").read_text())
    test = CompactionTest(spec)
    if spec.cell == "periodic":
        from mpfem.compaction.periodic import macro_inputs as periodic_inputs

        lengths, forces = periodic_inputs(records["cell"])
    elif spec.cell == "walls":
        lengths, forces = macro_inputs({f"{a}{k}": records[f"{a}{k}"] for a in AXES for k in "01"})
    else:
        raise InputError("--partial", f"{folder}: a {spec.cell} cell's checkpoint is not read here",
                         "let the run finish")
    return box_measures(lengths, forces, test.solid_volume, axial_axis=spec.axial_axis,
                        initial_lengths=test.lengths0)
