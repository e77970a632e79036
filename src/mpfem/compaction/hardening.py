"""Identify the particle hardening law from a die curve: the inverse problem of thesis ch. 6.

The thesis chose its particle hardening law (Fig. 6-1) by hand until MPFEM matched the
instrumented die. Here the law is the unknown of a least-squares problem in which every residual
evaluation is one MPFEM compaction run (``CompactionTest``) along the target's path.

Unknown: a monotone piecewise-linear hardening table of N rows, (eps_p, sigma_y) with
``eps_p[0] = 0``. Parameters: ``x_0 = ln sigma_0`` and ``x_k = ln(sigma_k / sigma_{k-1}) >= 0``
(k >= 1), so box bounds keep the table non-decreasing and a uniform scaling of the table moves
``x_0`` alone. With ``yield_stress`` given, ``sigma_0`` is fixed and ``x_0`` leaves the vector.

Residual at each target density rho_i (relative misfit, compressive positive):

    r_i = (sigma_fit(rho_i) - sigma_target(rho_i)) / max(sigma_target(rho_i), REL_FLOOR * max sigma_target)

(the floor keeps the near-zero stresses of the rearrangement stage from dominating); with a
``lateral_stress`` column its residuals, normalised the same way, are appended.

Method (docs/fit.md gives the defence and measured costs):

1. Warm start. One run with the initial table (default ``INITIAL_SHAPE``). The die stress is
   nearly proportional to a uniform scaling of the table (exactly for rigid-plastic particles, whose plastic strains are set by the
   kinematics), so the least-squares scale ``c`` of that one run's curve against the target
   scales the table. The same run's element plastic strains fix the table's strain axis:
   ``eps_k = eps_max (k / (N - 1))^2`` with ``eps_max`` the ``EPS_QUANTILE`` quantile of the
   final element eqps (the quadratic spacing puts rows where most material is). The scaled
   table is run again; when its axis and scale move by less than ``AXIS_TOLERANCE`` and
   ``SCALE_TOLERANCE`` that run is the start, else the step repeats (``WARM_START_RUNS`` at most).
2. Trust-region Gauss-Newton (``scipy.optimize.least_squares``, ``trf``, box bounds) on ``x``.
   Sensitivities: forward finite differences (step ``FD_STEP`` in ``x``, the N runs of one
   Jacobian in parallel worker processes), then Broyden secant updates from every later run;
   the finite-difference Jacobian is rebuilt when a Broyden step gains less than
   ``BROYDEN_MIN_GAIN`` of the misfit.
3. Stop when the rms misfit is below ``GOAL_RMS``, when the trust region converges, or at
   ``max_runs``. Acceptance: ``max_rel_error <= ACCEPT_MAX_REL_ERROR`` gives status
   "converged", anything else status "failed" (the CLI exits 1): a bad fit is never reported
   as good.

A curve the model cannot reach is refused before the fit where that can be seen (densities
outside (rho0, 1.05), stresses that fall with density, a scale that asks for a yield stress
near the particle's modulus) with an ``InputError``.
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from mpfem.errors import InputError

#: Relative misfit floor, as a fraction of the target's largest stress: below it the
#: rearrangement stage's small stresses are compared in absolute terms.
REL_FLOOR = 0.05
#: Highest relative density a target may reach (the cell is squeezed past full density only by
#: the particles' elastic compression).
MAX_TARGET_DENSITY = 1.05
#: A target stress may fall with density by at most this fraction of its largest value (small
#: cells show rearrangement dips of a few percent); more is not a compaction curve.
MONOTONE_TOLERANCE = 0.1
#: Quantile of the element plastic strains that sets the last row of the table's strain axis.
EPS_QUANTILE = 0.95
#: Forward finite-difference step in the log parameters (5 % in a yield stress): well above the
#: round-off of a run and small against the curvature of the misfit.
FD_STEP = 0.05
#: Rebuild the finite-difference Jacobian when a Broyden step lowers the rms misfit by less
#: than this fraction.
BROYDEN_MIN_GAIN = 0.3
#: Stop when the rms relative misfit falls below this (MPFEM curves of small cells wiggle by
#: about this much from particle rearrangement; fitting below it fits noise).
GOAL_RMS = 0.005
#: Trust-region stops: a step below 1 % in the yield stresses, or a cost (sum of squared
#: misfits) falling by less than 1 % in a step. Each evaluation is a run: finer steps cost runs
#: and move the table by less than the curve determines it (docs/fit.md, limits).
STEP_TOLERANCE = 1e-2
COST_TOLERANCE = 1e-2
#: Accept a fit whose largest relative misfit is at most this.
ACCEPT_MAX_REL_ERROR = 0.05
#: A warm start that asks for a yield stress above this fraction of E means the particles
#: would stay elastic: the target is out of the model's reach.
MAX_YIELD_OVER_E = 0.2
#: Warm start: at most this many runs of scaling the table and moving its strain axis; it ends
#: when the axis moves by less than AXIS_TOLERANCE and the scale by less than SCALE_TOLERANCE.
WARM_START_RUNS = 3
AXIS_TOLERANCE = 0.25
SCALE_TOLERANCE = 0.1
#: Fits restarted on a moved strain axis at most this many times.
AXIS_UPDATES = 2
#: Smallest starting log ratio of successive rows (0.1 %): the start lies strictly inside the bounds.
MIN_RATIO_LOG = 1e-3
#: Default number of table rows and run budget.
DEFAULT_ROWS = 5
DEFAULT_MAX_RUNS = 40
TARGET_COLUMNS = ("relative_density", "axial_stress")
#: Starting shape of a fit when no compaction file gives a hardening table (eps_p, MPa): the
#: invented table that was mpfem's default before the identification on the thesis curve
#: (40 MPa, hardening to 3.5x at eps_p = 1); the shipped default
#: (``THESIS_PARTICLE_HARDENING``) was identified from it, so the command is reproducible.
INITIAL_SHAPE = ((0.0, 40.0), (0.05, 52.0), (0.2, 75.0), (0.5, 105.0), (1.0, 140.0))


# -- the target -------------------------------------------------------------------------------
@dataclass
class TargetCurve:
    """A die curve to fit: relative density and axial Cauchy stress (MPa, compressive positive),
    optionally the lateral Cauchy stress."""

    relative_density: np.ndarray
    axial_stress: np.ndarray
    lateral_stress: np.ndarray | None = None
    source: str = ""

    def __post_init__(self):
        self.relative_density = np.asarray(self.relative_density, dtype=np.float64)
        self.axial_stress = np.asarray(self.axial_stress, dtype=np.float64)
        if self.lateral_stress is not None:
            self.lateral_stress = np.asarray(self.lateral_stress, dtype=np.float64)
        where = self.source or "target"
        rd, sa = self.relative_density, self.axial_stress
        if rd.ndim != 1 or rd.size < 2 or sa.shape != rd.shape:
            raise InputError(where, "needs at least two rows of relative_density, axial_stress")
        if self.lateral_stress is not None and self.lateral_stress.shape != rd.shape:
            raise InputError(where, "lateral_stress must have one value per row")
        if not (np.all(np.isfinite(rd)) and np.all(np.isfinite(sa))):
            raise InputError(where, "contains NaN or inf")
        if np.any(np.diff(rd) <= 0):
            raise InputError(where, "relative_density must increase strictly from row to row",
                             "sort the rows by density and drop repeated densities")
        if rd[-1] >= MAX_TARGET_DENSITY:
            raise InputError(where, f"relative density {rd[-1]:.4g} is not below {MAX_TARGET_DENSITY}",
                             "is the density in kg/m^3? divide by the solid density")
        if sa.max() <= 0:
            raise InputError(where, "axial_stress is never positive (compressive stress is positive, MPa)")
        drop = np.maximum.accumulate(sa) - sa
        if drop.max() > MONOTONE_TOLERANCE * sa.max():
            k = int(np.argmax(drop))
            raise InputError(where, f"axial_stress falls by {drop[k]:.3g} MPa ({drop[k] / sa.max():.0%} of its "
                             f"maximum) by relative density {rd[k]:.4g}: a die curve rises with density",
                             f"check the columns and signs; dips up to {MONOTONE_TOLERANCE:.0%} are accepted")

    def check_reachable(self, rd0: float) -> None:
        """The model starts at the packing's relative density ``rd0``: every target point lies above it."""
        if self.relative_density[0] <= rd0:
            raise InputError(self.source or "target",
                             f"starts at relative density {self.relative_density[0]:.4g}, at or below the "
                             f"packing's initial {rd0:.4g}; the model curve begins there",
                             f"drop the rows at relative density <= {rd0:.4g} or use a looser packing")

    def within(self, lo: float, hi: float) -> "TargetCurve":
        """The rows with ``lo <= relative_density <= hi`` (a fit over the densities a packing
        reaches); fewer than two left is an ``InputError``."""
        keep = (self.relative_density >= lo) & (self.relative_density <= hi)
        if keep.sum() < 2:
            raise InputError("--density-range", f"{lo:.4g},{hi:.4g} keeps {int(keep.sum())} of the target's "
                             f"{keep.size} rows ({self.relative_density[0]:.4g} -> {self.relative_density[-1]:.4g})",
                             "give a range that holds at least two target densities")
        lateral = None if self.lateral_stress is None else self.lateral_stress[keep]
        return TargetCurve(self.relative_density[keep], self.axial_stress[keep], lateral,
                           source=f"{self.source or 'target'}, relative density {lo:.4g}-{hi:.4g}")

    def normalisers(self, values: np.ndarray) -> np.ndarray:
        return np.maximum(values, REL_FLOOR * values.max())


def read_target(path: str | Path) -> TargetCurve:
    """Read TARGET.csv: a header naming ``relative_density`` and ``axial_stress`` (MPa, Cauchy,
    compressive positive), optionally ``lateral_stress``; other columns are ignored."""
    path = Path(path)
    if not path.is_file():
        raise InputError("TARGET.csv", f"{path} does not exist")
    lines = [ln for ln in path.read_text().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError(str(path), "is empty")
    header = [h.strip() for h in lines[0].split(",")]
    missing = [c for c in TARGET_COLUMNS if c not in header]
    if missing:
        raise InputError(str(path), f"has no column {', '.join(missing)} (header: {','.join(header)})",
                         "columns relative_density,axial_stress[,lateral_stress]")
    try:
        rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]], dtype=np.float64)
    except ValueError as exc:
        raise InputError(str(path), f"a value is not a number ({exc})") from None
    if rows.ndim != 2 or rows.shape[1] != len(header):
        raise InputError(str(path), "every row needs one value per header column")
    col = {h: rows[:, k] for k, h in enumerate(header)}
    return TargetCurve(col["relative_density"], col["axial_stress"], col.get("lateral_stress"), source=str(path))


#: Keys of a one-step programme that the target replaces: each run ends at the target's density.
TARGET_KEYS = ("to_density", "to_strain", "to_stress")


def spec_from_config(config: str | Path | None = None, *, packing: str | None = None, path: str | None = None):
    """The ``CompactionSpec`` of the calibration runs: defaults, then the compaction file
    (``mpfem.compaction.config.read_config``, the file of ``mpfem compact --config``; its
    ``[material] hardening`` is the starting shape of the fit, its one ``[[step]]`` gives the path
    and duration, the target replaces the step's end), then ``packing`` and ``path`` when given.
    A programme of several steps is an ``InputError``: the target is one monotone loading."""
    from mpfem.compaction.cell import CompactionSpec
    from mpfem.compaction.config import read_config

    kwargs = read_config(config)["spec"] if config is not None else {}
    if "steps" in kwargs:
        raise InputError("--config [[step]]", "the calibration runs one loading step along the target's path",
                         "keep a single [[step]] (path, duration) without unload, or none")
    for key in TARGET_KEYS:
        kwargs.pop(key, None)
    if packing is not None:
        kwargs["packing"] = packing
    if path is not None:
        kwargs["path"] = path
    return CompactionSpec(**kwargs)


def config_hardening(config: str | Path | None):
    """The ``[material] hardening`` table of the compaction file, or None when it sets none
    (the fit then starts from ``INITIAL_SHAPE``, not from the shipped default)."""
    from mpfem.compaction.config import read_config

    return read_config(config)["spec"].get("hardening") if config is not None else None


def thesis_closed_die_target() -> TargetCurve:
    """The thesis's own MPFEM closed-die curve (Appendix, 11 complementary-work levels), as a
    target: axial Cauchy stress ``sigma_a = (T_h + 2 T_e / 3) / J`` (closed die: T_a - T_r = T_e),
    ``J = rho0 / rho`` with the initial density rho0 the median of ``T / sigma * rho`` over every
    pair of the table (the Appendix's own Cauchy columns disagree with it by up to 10 % on the
    closed-die path, docs/fit.md), relative density ``rho / 1480 kg/m^3``: about 0.69 -> 1.006."""
    from mpfem.compaction.cell import THESIS_PARTICLE
    from mpfem.post.equal_work import paths_from_table, thesis_appendix_path

    paths = paths_from_table(thesis_appendix_path(), solid_density=THESIS_PARTICLE["density"])
    ratios = np.concatenate([m[t] / m[c] * m["relative_density"] for m in paths.values()
                             for t, c in (("T_e", "Sigma_e"), ("T_h", "Sigma_h"))])
    rd0 = float(np.median(ratios[np.isfinite(ratios) & (ratios > 0)]))
    die = paths["Closed die"]
    rd = die["relative_density"]
    return TargetCurve(rd, (die["T_h"] + 2.0 * die["T_e"] / 3.0) * rd / rd0,
                       source="thesis Appendix, closed die")


# -- one forward evaluation -------------------------------------------------------------------
@dataclass
class ForwardRun:
    """What one model run gives: its curve and the element plastic strains at its end."""

    relative_density: np.ndarray
    axial_stress: np.ndarray
    lateral_stress: np.ndarray
    eqps: np.ndarray
    wall_s: float = 0.0

    def at(self, rd: np.ndarray, lateral: bool = False) -> np.ndarray:
        """The run's stress interpolated at the relative densities ``rd`` (MPa)."""
        y = self.lateral_stress if lateral else self.axial_stress
        return np.interp(rd, self.relative_density, y)


def _run_table(spec_json: str, packing, table) -> dict:
    """One compaction run with hardening ``table`` (in a worker process or in this one)."""
    from mpfem.compaction.cell import CompactionSpec, CompactionTest

    if isinstance(packing, str):
        from mpfem.mesh.packing_io import read_packing

        packing = read_packing(packing)
    spec = replace(CompactionSpec.from_json(spec_json), hardening=tuple(map(tuple, table)))
    t0 = time.perf_counter()
    r = CompactionTest(spec, packing=packing).run()
    eqps = np.concatenate([sv[:, 6] for sv in r.result.state.statevars if sv is not None] or [np.zeros(0)])
    return {"relative_density": np.asarray(r.macro["relative_density"]), "axial_stress": np.asarray(r.macro["Sigma_a"]),
            "lateral_stress": np.asarray(r.macro["Sigma_r"]), "eqps": eqps, "wall_s": time.perf_counter() - t0}


class CompactionForward:
    """The forward model: MPFEM compaction runs of one spec that differ only in the hardening
    table, run ``workers`` at a time in local processes (``concurrent.futures``).

    ``spec``: a ``CompactionSpec`` (its target is replaced, see ``prepare``); ``packing``: a
    ``Packing`` object (else ``spec.packing`` or the default packing is read).
    """

    def __init__(self, spec, packing=None, workers: int = 2):
        from mpfem.mesh.packing_io import default_packing_path, read_packing

        if spec.model != "j2":
            raise InputError("material.model", f"a hardening law needs the j2 model, not {spec.model!r}")
        self.spec = spec
        self.packing = packing if packing is not None else read_packing(spec.packing or default_packing_path())
        box = np.asarray(self.packing.box_max) - np.asarray(self.packing.box_min)
        self.rd0 = float(self.packing.solid_volume) / float(np.prod(box))
        self.E = spec.E
        self.workers = max(1, int(workers))
        self._pool = None
        self._tmp = None

    def prepare(self, target: TargetCurve) -> None:
        """Check the target against the packing and set each run's end: the axial strain that
        takes the cell to the target's last density (a strain, not a density, since a target may
        pass full density by elastic compression), so that each run is the compaction
        ``mpfem compact`` runs to that density.

        No margin past it: the step's smooth strain history spans the whole run, so the curve
        at a density depends on where the run ends (on the 8-granule packing of the round-trip
        test, the true table's curve run 0.005 past the target's end missed the target made by
        ``to_density`` by rms 1.47 %, max 6.5 % with selective mass scaling and 0.69 %, 2.3 %
        without; exactly to its end, by 0). The last history row is written at the end of the
        run (``Simulation``: on the finishing step), so the curve covers the target."""
        from mpfem.compaction.path import LoadingPath

        target.check_reachable(self.rd0)
        k = LoadingPath.parse(self.spec.path).volume_exponent()
        if k <= 0:
            raise InputError("--path", f"path {self.spec.path} does not densify; a stress-density target needs one "
                             "that does", "closed-die, iso or sr=RATIO with RATIO > -1/2")
        rd_end = float(target.relative_density[-1])
        self.spec = replace(self.spec, to_density=None, to_strain=math.log(rd_end / self.rd0) / k, to_stress=None)

    def __call__(self, tables: list, done=None) -> list[ForwardRun]:
        """Run every table; ``done(k, run)`` is called as each finishes (in completion order)."""
        spec_json = self.spec.to_json()
        out = [None] * len(tables)
        if self.workers == 1 or len(tables) == 1:
            for k, t in enumerate(tables):
                out[k] = ForwardRun(**_run_table(spec_json, self.packing, t))
                if done:
                    done(k, out[k])
            return out
        from concurrent.futures import as_completed

        pool, packing = self._executor()
        futures = {pool.submit(_run_table, spec_json, packing, t): k for k, t in enumerate(tables)}
        for fut in as_completed(futures):
            k = futures[fut]
            out[k] = ForwardRun(**fut.result())
            if done:
                done(k, out[k])
        return out

    def _executor(self):
        if self._pool is None:
            from mpfem.mesh.packing_io import write_packing

            # workers read the packing from disk rather than receiving the meshes by pickle
            self._tmp = tempfile.TemporaryDirectory(prefix="mpfem-calibrate-")
            write_packing(self.packing, self._tmp.name, surfaces=False)
            from mpfem.solver.threads import worker_pool

            self._pool = worker_pool(self.workers)  # spawned, each worker with its share of the threads
        return self._pool, str(Path(self._tmp.name) / "packing.json")

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


# -- the fit ----------------------------------------------------------------------------------
@dataclass
class HardeningFit:
    """The identified table and how well it fits. ``curve``: rows of relative_density,
    axial_stress_target, axial_stress_fit (MPa) (and lateral_* with a lateral target);
    ``history``: one dict per run (run, table, rms, max, wall_s)."""

    hardening: list
    rms_rel_error: float
    max_rel_error: float
    runs: int
    wall_s: float
    curve: list
    status: str
    eps_reached: float
    message: str = ""
    history: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"hardening": self.hardening, "rms_rel_error": self.rms_rel_error,
                "max_rel_error": self.max_rel_error, "runs": self.runs, "wall_s": self.wall_s,
                "curve": self.curve, "status": self.status}

    def toml(self) -> str:
        rows = ", ".join(f"[{e:.6g}, {s:.6g}]" for e, s in self.hardening)
        return (f"# identified by mpfem calibrate hardening: rms misfit {self.rms_rel_error:.2%}, "
                f"max {self.max_rel_error:.2%}, {self.runs} runs; table valid up to eps_p = {self.eps_reached:.3g}\n"
                f"[material]\nhardening = [{rows}]\n")

    def write(self, folder: str | Path) -> dict:
        """hardening.json, hardening.toml, hardening.csv and fit.png in ``folder``."""
        import json

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        files = {"json": folder / "hardening.json", "toml": folder / "hardening.toml",
                 "csv": folder / "hardening.csv", "plot": folder / "fit.png"}
        files["json"].write_text(json.dumps(self.to_dict(), indent=1))
        files["toml"].write_text(self.toml())
        files["csv"].write_text("eqps,yield_stress\n" + "".join(f"{e:.6g},{s:.6g}\n" for e, s in self.hardening))
        plot_fit(self, files["plot"])
        return files


def strain_axis(eqps: np.ndarray, rows: int) -> np.ndarray:
    """Rows of the table's plastic-strain axis from the plastic strains a run reached."""
    eqps = np.asarray(eqps)
    eps_max = float(np.quantile(eqps, EPS_QUANTILE)) if eqps.size else 0.0
    if rows > 1 and not eps_max > 0:
        raise InputError("target", "the first run reached no plastic strain, so the curve says nothing about "
                         "hardening", "compact further (a higher final density) or lower the yield guess")
    return eps_max * (np.arange(rows) / max(rows - 1, 1)) ** 2


def table_from_params(x: np.ndarray, eps: np.ndarray, yield_stress: float | None) -> np.ndarray:
    """The hardening table (rows, 2) of parameters ``x`` (see the module docstring)."""
    logs = np.concatenate([[math.log(yield_stress)], x]) if yield_stress is not None else np.asarray(x)
    return np.column_stack([eps, np.exp(np.cumsum(logs))])


def params_from_table(sigma: np.ndarray, yield_stress: float | None) -> np.ndarray:
    sigma = np.maximum.accumulate(np.asarray(sigma, dtype=np.float64))
    logs = np.diff(np.log(sigma), prepend=0.0)
    return logs[1:] if yield_stress is not None else logs


class _Stop(Exception):
    """Raised inside the residual function to end the fit early (goal reached, budget spent)."""


def identify_hardening(target: TargetCurve, forward, rows: int = DEFAULT_ROWS, yield_stress: float | None = None,
                       initial=None, max_runs: int = DEFAULT_MAX_RUNS, goal_rms: float = GOAL_RMS,
                       progress=None) -> HardeningFit:
    """Fit a ``rows``-row monotone hardening table so that ``forward`` reproduces ``target``.

    ``forward(tables, done) -> list[ForwardRun]`` runs the model for each table (``done(k, run)``
    as each ends); ``CompactionForward`` is the MPFEM one, ``forward.prepare(target)`` is called
    first if it exists and ``forward.E`` (MPa), if present, bounds the yield stress.
    ``initial``: table whose shape starts the fit (default ``INITIAL_SHAPE``);
    ``yield_stress`` fixes the first row (MPa); ``goal_rms`` ends the fit once the rms misfit is
    below it; ``progress(line)`` receives one line per run.
    """
    from scipy.optimize import least_squares

    if rows < 1:
        raise InputError("--rows", f"need at least one row, got {rows}")
    if yield_stress is not None and not yield_stress > 0:
        raise InputError("--yield", "the initial yield stress must be positive (MPa)")
    if yield_stress is not None and rows == 1:
        raise InputError("--rows", "one row with --yield fixed leaves nothing to fit", "use --rows 2 or more")
    if max_runs < rows + 2:
        raise InputError("--max-runs", f"{max_runs} runs cannot fit {rows} rows (one Jacobian alone needs {rows})")
    if hasattr(forward, "prepare"):
        forward.prepare(target)
    say = progress or (lambda line: None)
    t0 = time.perf_counter()
    rd = target.relative_density
    stresses = [target.axial_stress] + ([target.lateral_stress] if target.lateral_stress is not None else [])
    norms = [target.normalisers(s) for s in stresses]
    history: list[dict] = []

    def residual_of(run: ForwardRun) -> np.ndarray:
        fits = [run.at(rd)] + ([run.at(rd, lateral=True)] if len(stresses) > 1 else [])
        return np.concatenate([(f - s) / n for f, s, n in zip(fits, stresses, norms)])

    def evaluate(tables: list, labels: list) -> list[np.ndarray]:
        def done(k, run):
            r = residual_of(run)
            history.append({"run": len(history) + 1, "table": tables[k].tolist(), "rms": _rms(r),
                            "max": float(np.abs(r).max()), "wall_s": run.wall_s, "residual": r, "forward": run})
            sig = " ".join(f"{s:.4g}" for s in tables[k][:, 1])
            say(f"run {len(history):3d} ({labels[k]}): sigma_y = [{sig}] MPa  rms {_rms(r):.2%}  "
                f"max {np.abs(r).max():.2%}  {run.wall_s:.1f} s")
        runs = forward(tables, done)
        return [residual_of(r) for r in runs]

    # 1. warm start: the initial shape, scaled and put on the strain axis the runs reach
    table = np.asarray(initial if initial is not None else INITIAL_SHAPE, dtype=np.float64)
    if yield_stress is not None:
        table = np.column_stack([table[:, 0], table[:, 1] * (yield_stress / table[0, 1])])
    E = getattr(forward, "E", None)
    w = 1.0 / norms[0] ** 2
    eps, start = None, None
    for k in range(WARM_START_RUNS):
        r = evaluate([table], ["warm start"])[0]
        run = history[-1]["forward"]
        f0 = run.at(rd)
        if not np.any(f0 > 0):
            raise InputError("target", "the first run carries no axial stress at the target's densities",
                             "the target's densities lie in the packing's rearrangement stage; compact further")
        scale = float(np.sum(w * f0 * stresses[0]) / np.sum(w * f0 * f0)) if yield_stress is None else 1.0
        eps_new = strain_axis(run.eqps, rows)
        if eps is not None and abs(eps_new[-1] / eps[-1] - 1) < AXIS_TOLERANCE and abs(scale - 1) < SCALE_TOLERANCE:
            start = r  # this run's table is the start: no run wasted on a near-copy of it
            break
        sigma = np.interp(eps_new, table[:, 0], table[:, 1]) * scale
        if E is not None and sigma[0] > MAX_YIELD_OVER_E * E:
            raise InputError(target.source or "target",
                             f"the curve needs particle yield stresses near {sigma[0]:.4g} MPa ({scale:.3g} x the "
                             f"last guess), over {MAX_YIELD_OVER_E:.0%} of E = {E:.4g} MPa: the particles would stay "
                             "nearly elastic and no hardening table reaches it",
                             "check the stress units (MPa) and the material's E")
        eps, table = eps_new, np.column_stack([eps_new, sigma])
    x0 = params_from_table(table[:, 1], yield_stress)
    lower = np.zeros(x0.size)
    if yield_stress is None:
        lower[0] = -np.inf
    if start is None or not np.all(x0 > lower):
        start = None
        x0 = np.maximum(x0, lower + MIN_RATIO_LOG)  # strictly inside: trf would nudge a point on a bound

    # 2. trust-region Gauss-Newton, finite-difference then Broyden sensitivities
    def trust_region(eps, x0, start) -> str:
        if start is not None and _rms(start) <= goal_rms:
            return "goal"  # the warm start's run is at the goal already: no Jacobian to pay for
        cache: dict[bytes, np.ndarray] = {} if start is None else {x0.tobytes(): start}
        order: list[tuple[np.ndarray, np.ndarray]] = []
        state = {"J": None, "anchor": None, "cost_at_jac": None, "fresh": False}

        def check_stop(r):
            if _rms(r) <= goal_rms:
                raise _Stop("goal")
            if len(history) >= max_runs:
                raise _Stop("budget")

        def fun(x):
            key = np.asarray(x).tobytes()
            if key not in cache:
                if len(history) >= max_runs:
                    raise _Stop("budget")
                cache[key] = evaluate([table_from_params(x, eps, yield_stress)], ["trial"])[0]
                order.append((np.array(x), cache[key]))
                check_stop(cache[key])
            return cache[key]

        def finite_difference(x, r):
            steps = []
            for k in range(x.size):
                xk = np.array(x)
                xk[k] += FD_STEP
                steps.append(xk)
            if len(history) + len(steps) > max_runs:
                raise _Stop("budget")
            res = evaluate([table_from_params(xk, eps, yield_stress) for xk in steps],
                           [f"d/dx{k}" for k in range(x.size)])
            for xk, rk in zip(steps, res):
                cache[xk.tobytes()] = rk
            return np.column_stack([(rk - r) / FD_STEP for rk in res])

        def jac(x):
            x = np.asarray(x)
            r = fun(x)
            J, anchor = state["J"], state["anchor"]
            gain = 1.0 - _rms(r) / state["cost_at_jac"] if state["cost_at_jac"] else 0.0
            fresh = J is None or (gain < BROYDEN_MIN_GAIN and not state["fresh"])
            if fresh:  # first, or a Broyden step that gained little: rebuild by finite differences
                J = finite_difference(x, r)
            else:
                xa, ra = anchor
                for xp, rp in order:  # secant updates from every run since the last Jacobian
                    dx = xp - xa
                    if np.dot(dx, dx) > 0:
                        J = J + np.outer(rp - ra - J @ dx, dx) / np.dot(dx, dx)
            order.clear()
            state.update(J=J, anchor=(x.copy(), r), cost_at_jac=_rms(r), fresh=fresh)
            return J

        try:
            least_squares(fun, x0, jac=jac, bounds=(lower, np.full(x0.size, np.inf)), method="trf",
                          xtol=STEP_TOLERANCE, ftol=COST_TOLERANCE, gtol=1e-8, x_scale=1.0)
        except _Stop as stop:
            return str(stop)
        return "converged"

    def best_on(eps):
        return min((h for h in history if len(h["table"]) == rows and np.allclose(np.asarray(h["table"])[:, 0], eps)),
                   key=lambda h: h["rms"])

    # the plastic strains move with the table: when the best run's reach off the axis, move the
    # axis (the table interpolated onto it) and fit again (a fit at the goal usually stays there:
    # one run)
    for _ in range(AXIS_UPDATES + 1):
        stop = trust_region(eps, x0, start)
        best = best_on(eps)
        eps_best = strain_axis(best["forward"].eqps, rows)
        if stop == "budget" or abs(eps_best[-1] / eps[-1] - 1) < AXIS_TOLERANCE or len(history) >= max_runs:
            break
        t = np.asarray(best["table"])
        say(f"strain axis moved: the best run reaches eqps {eps_best[-1]:.3g}, the table ended at {eps[-1]:.3g}")
        eps, start = eps_best, None
        x0 = np.maximum(params_from_table(np.interp(eps, t[:, 0], t[:, 1]), yield_stress), lower + MIN_RATIO_LOG)
    message = {"goal": f"rms misfit below the goal {goal_rms:.2%}", "budget": f"run budget ({max_runs}) spent",
               "converged": "trust region converged"}[stop]
    table = np.asarray(best["table"])
    r = best["residual"]
    run = best["forward"]
    curve = []
    fit_a = run.at(rd)
    fit_l = run.at(rd, lateral=True) if target.lateral_stress is not None else None
    for i in range(rd.size):
        row = {"relative_density": float(rd[i]), "axial_stress_target": float(target.axial_stress[i]),
               "axial_stress_fit": float(fit_a[i])}
        if fit_l is not None:
            row.update(lateral_stress_target=float(target.lateral_stress[i]), lateral_stress_fit=float(fit_l[i]))
        curve.append(row)
    max_err = float(np.abs(r).max())
    status = "converged" if max_err <= ACCEPT_MAX_REL_ERROR else "failed"
    if status == "failed":
        message += f"; max misfit {max_err:.1%} is above the acceptance threshold {ACCEPT_MAX_REL_ERROR:.0%}"
    return HardeningFit(hardening=table.tolist(), rms_rel_error=_rms(r), max_rel_error=max_err, runs=len(history),
                        wall_s=time.perf_counter() - t0, curve=curve, status=status, eps_reached=float(eps_best[-1]),
                        message=message,
                        history=[{k: v for k, v in h.items() if k not in ("residual", "forward")} for h in history])


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(r))))


def plot_fit(fit: HardeningFit, path: str | Path, extra: dict | None = None) -> Path:
    """Target against fit (stress-density) and the identified table; ``extra``: more curves
    {label: (relative_density, axial_stress)} to draw on the first panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rd = [c["relative_density"] for c in fit.curve]
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.8))
    a.plot(rd, [c["axial_stress_target"] for c in fit.curve], "ko", ms=3, label="target")
    a.plot(rd, [c["axial_stress_fit"] for c in fit.curve], "C0-", label="MPFEM, identified law")
    if fit.curve and "lateral_stress_target" in fit.curve[0]:
        a.plot(rd, [c["lateral_stress_target"] for c in fit.curve], "ks", ms=3, mfc="none", label="target lateral")
        a.plot(rd, [c["lateral_stress_fit"] for c in fit.curve], "C1-", label="MPFEM lateral")
    for label, (x, y) in (extra or {}).items():
        a.plot(x, y, "--", label=label)
    a.set_xlabel("relative density")
    a.set_ylabel("axial Cauchy stress (MPa)")
    a.set_title(f"{fit.status}: rms {fit.rms_rel_error:.2%}, max {fit.max_rel_error:.2%}, {fit.runs} runs")
    a.legend(fontsize=8)
    t = np.asarray(fit.hardening)
    b.plot(t[:, 0], t[:, 1], "C0o-")
    b.set_xlabel("equivalent plastic strain")
    b.set_ylabel("yield stress (MPa)")
    b.set_title("identified hardening (constant past the last row)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
