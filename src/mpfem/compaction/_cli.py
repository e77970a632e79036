"""``mpfem compact`` (the main job) and ``mpfem campaign``."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from mpfem.compaction.config import CELL_KINDS, DEFAULT_OUT
from mpfem.errors import InputError


def _mass_scaling(text: str | None):
    if text is None:
        return None
    key, _, value = text.partition("=")
    if key not in ("target_dt", "factor", "none") or (key != "none" and not value):
        raise InputError("--mass-scaling", f"{text!r} is not target_dt=SECONDS, factor=F or none",
                         "e.g. --mass-scaling target_dt=2e-7")
    if key == "none":
        return {}
    try:
        return {key: float(value)}
    except ValueError:
        raise InputError("--mass-scaling", f"{value!r} is not a number") from None


def _add_common(p) -> None:
    p.add_argument("--config", metavar="FILE.toml", help="compaction file (docs/compaction.md); options given "
                                                          "on the command line override it")
    p.add_argument("--packing", help="packing folder or packing.json (default: the embedded default packing; "
                                     "--cell periodic: the embedded default periodic packing)")
    p.add_argument("--cell", choices=CELL_KINDS, help="the packing in six rigid walls (default), a periodic cell, "
                                                      "or a die (a packing from `mpfem packing --cylinder`): "
                                                      "[cell] kind")
    p.add_argument("--to-density", type=float, help="final relative density (default 0.85)")
    p.add_argument("--to-strain", type=float, help="final axial Hencky strain (compressive positive)")
    p.add_argument("--to-stress", type=float, help="final axial Cauchy stress, MPa")
    p.add_argument("--mass-scaling", help="target_dt=S, factor=F or none (default target_dt=2e-7)")
    p.add_argument("--duration", type=float, help="loading time, s (default scales with the volume strain)")
    p.add_argument("--friction", type=float, help="inter-particle friction coefficient (0.2)")
    p.add_argument("--element", help="tet4-anp (default) or tet4")
    p.add_argument("--threads", type=int, help="numba threads (default: one below 2,500 elements, else all of "
                   "NUMBA_NUM_THREADS; the same bits on any count; on a busy machine --threads 1 is faster)")
    p.add_argument("--contact-mass-scaling", action=argparse.BooleanOptionalAction, default=None,
                   help="add mass to the nodes in contact so that the penalty springs keep the target increment "
                        "(default: on for the walls and die cells, off for the periodic cell)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def register(subparsers) -> None:
    p = subparsers.add_parser("compact", help="closed-die (or other path) compaction of a packing: the main job",
                              description="Compact a packing in six rigid walls along a strain path (or a "
                                          "loading programme from --config) and print the stress-density "
                                          "table and the run summary.")
    _add_common(p)
    p.add_argument("--print-config", action="store_true", help="print the defaults as a compaction file and exit")
    p.add_argument("--path", help="closed-die, iso or sr=RATIO (default closed-die)")
    p.add_argument("--out", help=f"output folder (default {DEFAULT_OUT})")
    p.add_argument("--fields-every", type=int, help="VTU field output every N steps (default 0: none)")
    p.add_argument("--checkpoint-every", type=int,
                   help=f"checkpoint every N steps (default {CLI_CHECKPOINT_EVERY}; 0: none)")
    p.add_argument("--resume", metavar="DIR", help="resume the run whose output folder is DIR")
    p.add_argument("--moduli", action="store_true",
                   help="append a tangent-moduli probe step after the loading (summary key moduli)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--pictures", type=picture_count, default=0, metavar="N",
                   help="besides compact.png of the final state, N pictures of stages (pictures/, and a GIF)")
    p.set_defaults(func=_compact)

    c = subparsers.add_parser("campaign", help="run several loading paths on one packing -> equal-work table",
                              description="Run loading paths in parallel and write the equal complementary-work "
                                          "table that `mpfem fit cocks-sinka` reads.")
    _add_common(c)
    c.add_argument("--paths", default="all", help="'all' (the thesis's seven) or a comma list, e.g. closed-die,iso")
    c.add_argument("--workers", type=int, default=2, help="parallel runs (local processes), default 2")
    c.add_argument("--scheduler", help="dask.distributed scheduler address (default: local processes)")
    c.add_argument("--levels", help="comma list of complementary-work levels, MJ/m^3")
    c.add_argument("--out", default=f"{DEFAULT_OUT}/campaign", help="output folder")
    c.add_argument("--checkpoint-every", type=int, default=0,
                   help="checkpoint each path every N steps (default 0: none); run the same command again "
                        "to continue the interrupted paths")
    c.add_argument("--partial", action="store_true",
                   help="run nothing: write the table from the finished paths and the last checkpoints of "
                        "the others")
    c.set_defaults(func=_campaign)
    register_hardening(subparsers)


#: Checkpoint interval (steps) of a command-line run unless the file or --checkpoint-every says otherwise.
CLI_CHECKPOINT_EVERY = 2000
#: Command-line options that override a CompactionSpec field of the same name.
_OVERRIDES = ("packing", "cell", "friction", "element", "threads", "fields_every", "checkpoint_every",
              "contact_mass_scaling")
_TARGETS = ("to_density", "to_strain", "to_stress")


def spec_kwargs(args, path: str | None = None) -> tuple[dict, str | None]:
    """CompactionSpec keyword arguments: the CLI defaults, then the compaction file, then the
    command-line options; and the file's output folder (or None). A path or target on the
    command line (or ``path``) replaces the file's programme by one step."""
    from mpfem.compaction.config import read_config

    kwargs, out = {}, None
    if getattr(args, "config", None):
        cfg = read_config(args.config)
        kwargs.update(cfg["spec"])
        out = cfg["out"]
    for name in _OVERRIDES:
        value = getattr(args, name, None)
        if value is not None:
            kwargs[name] = value
    path = path or getattr(args, "path", None)
    targets = {k: getattr(args, k) for k in _TARGETS if getattr(args, k, None) is not None}
    if path is not None or targets:
        steps = kwargs.pop("steps", None)
        if path is None and steps:
            path = next((st["path"] for st in steps if "path" in st), None)
        if path is not None:
            kwargs["path"] = path
        if targets:
            for k in _TARGETS:
                kwargs.pop(k, None)
            kwargs.update(targets)
    if args.duration is not None:
        kwargs["duration"] = args.duration
    ms = _mass_scaling(args.mass_scaling)
    if ms is not None:
        kwargs["mass_scaling"] = ms or None
    return kwargs, out


#: Options that define a run: with ``--resume`` the run continues with the ones it was started
#: with (its compaction.json), so giving one is refused rather than ignored.
_RUN_OPTIONS = tuple(n for n in _OVERRIDES if n != "threads") + _TARGETS + (
    "config", "path", "duration", "mass_scaling", "moduli", "out")


def resumed_spec(args, spec):
    """``--resume``: the run's own spec, with ``--threads`` if given (the same bits on any thread
    count, so a checkpoint resumes on another; io.checkpoint.BIT_NEUTRAL_FIELDS). Any other run
    option is an ``InputError``: it would be silently ignored."""
    from dataclasses import replace

    given = [n for n in _RUN_OPTIONS if getattr(args, n, None) not in (None, False)]
    if given:
        flags = ", ".join("--" + n.replace("_", "-") for n in given)
        raise InputError("--resume", f"continues the run as it was started and takes no {flags}",
                         "only --threads (and --quiet, --json, --pictures) go with --resume; change the run "
                         "with a new one (--out)")
    return replace(spec, threads=args.threads) if args.threads is not None else spec


def with_moduli_probe(spec):
    """``--moduli``: the spec's programme (a plain run made one step) with a ``probe = "moduli"``
    step appended."""
    from dataclasses import asdict, replace

    steps = [{k: v for k, v in asdict(st).items() if v is not None} for st in spec.programme_steps()]
    return replace(spec, steps=steps + [{"probe": "moduli"}], to_density=None, to_strain=None, to_stress=None,
                   duration=None)


def spec_from_args(args, path: str | None = None):
    from mpfem.compaction.cell import CompactionSpec

    return CompactionSpec(**spec_kwargs(args, path)[0])


class ProgressBar:
    """tqdm bar over simulated time with relative density, axial stress and ALLKE/ALLIE."""

    def __init__(self, total: float, enabled: bool):
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="s", unit_scale=True, bar_format="{l_bar}{bar}| {postfix}")

    def __call__(self, test, state, energies):
        if self.bar is None:
            return
        rd = test.solid_volume / math.prod(test.edge_lengths(state))
        ie = energies["ALLIE"]
        ratio = energies["ALLKE"] / ie if ie > 0 else float("nan")
        self.bar.n = min(state.t, self.bar.total)
        self.bar.set_postfix_str(f"t={state.t:.3g}s rd={rd:.3f} Sa={test._axial_stress(state):.3g}MPa "
                                 f"KE/IE={ratio:.3g}", refresh=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def format_table(summary: dict, every: int = 1) -> str:
    rows = summary["curve"]
    lines = [f"{'axial strain':>13} {'rel. density':>13} {'Sigma_a MPa':>12} {'Sigma_r MPa':>12} "
             f"{'T_a MPa':>10} {'T_r MPa':>10}"]
    for r in rows[::every] + ([rows[-1]] if (len(rows) - 1) % every else []):
        lines.append(f"{r['axial_strain']:>13.4f} {r['relative_density']:>13.4f} {r['axial_cauchy']:>12.3f} "
                     f"{r['lateral_cauchy']:>12.3f} {r['axial_kirchhoff']:>10.3f} {r['lateral_kirchhoff']:>10.3f}")
    return "\n".join(lines)


TABLE_ROWS = 15


def format_programme(summary: dict) -> str:
    """One line per step of the programme: density and stress at its end, and for an unloading
    step the springback strain and the unloading modulus."""
    lines = ["loading programme:"]
    for d in summary["programme"]:
        text = (f"  step[{d['step']}] {d['label']:<28} rd {d['relative_density_start']:.4f} -> "
                f"{d['relative_density_end']:.4f}, stress {d.get('axial_stress_end', float('nan')):.4g} MPa")
        if d["kind"] == "unload":
            mod = d["unloading_modulus"]
            text += (f", springback {d['springback_strain']:.4g}, unloading modulus "
                     + (f"{mod:.4g} MPa" if mod is not None else "n/a"))
        if d.get("moduli"):
            m = d["moduli"]
            aniso = f"{m['anisotropy']:.4g}" if m["anisotropy"] else "n/a"
            text += (f", E {', '.join(f'{e:.4g}' for e in m['E'] or [])} MPa, anisotropy {aniso}, "
                     f"asymmetry {m['asymmetry']:.2%}, relaxation {m['relaxation']:.2%}")
        lines.append(text)
    return "\n".join(lines)


def _compact(args) -> int:
    from mpfem.compaction.cell import CompactionSpec, CompactionTest
    from mpfem.solver.report import format_summary

    if args.print_config:
        from mpfem.compaction.config import default_config_text

        print(default_config_text(CompactionSpec(checkpoint_every=CLI_CHECKPOINT_EVERY)), end="")
        return 0
    if args.resume:
        out = Path(args.resume)
        cfg = out / "compaction.json"
        if not cfg.is_file():
            raise InputError("--resume", f"{out} holds no compaction run (no compaction.json)")
        spec = resumed_spec(args, CompactionSpec.from_json(cfg.read_text()))
    else:
        kwargs, file_out = spec_kwargs(args)
        kwargs.setdefault("checkpoint_every", CLI_CHECKPOINT_EVERY)
        spec = CompactionSpec(**kwargs)
        if args.moduli:
            spec = with_moduli_probe(spec)
        out = Path(args.out or file_out or DEFAULT_OUT)
    test = CompactionTest(spec, out_dir=out)
    bar = ProgressBar(test.duration, enabled=not (args.quiet or args.json) and sys.stderr.isatty())
    test.progress = bar
    try:
        result = test.run(resume=bool(args.resume))
    finally:
        bar.close()
    pictures = write_pictures(out, args.pictures)
    s = result.summary
    if args.json:
        print(json.dumps(s, default=float))
        return 0
    print(f"mpfem compact: {s['particles']} particles, path {s['path']}, relative density "
          f"{s['relative_density_initial']:.3f} -> {s['relative_density_final']:.3f}")
    print(format_table(s, every=max(1, len(s["curve"]) // TABLE_ROWS)))
    if len(s["programme"]) > 1:
        print(format_programme(s))
    if s.get("status") != "completed":
        print(f"  STOPPED: {s['stopped_by']}")
    if "die_analysis" in s:  # the die cell: the instrumented die's quantities
        from mpfem.compaction.die import format_die

        print(format_die(s))
    if "materials" in s:  # a mixture: one line per material label
        from mpfem.compaction.particles import format_materials

        print(format_materials(s["materials"]))
    print("run summary:")
    print(format_summary(s))
    print(f"  output in {out}/ (compact.h5, curve.csv, summary.json, stress_density.png, kirchhoff_path.png, "
          f"particles.csv, coordination.png, {', '.join(pictures)})")
    return 0


def _campaign(args) -> int:
    from mpfem.compaction.campaign import run_campaign

    report = run_campaign(args, spec_from_args)
    if args.json:
        print(json.dumps(report, default=float))
    else:
        for row in report["paths"]:
            print(f"  {row['path']:<12} {row['status']:<9} rd {row.get('relative_density_final', float('nan')):.3f}"
                  f"  wall {row.get('wall_s', 0.0):.1f} s")
        print(f"equal complementary-work table: {report['table']}")
    return 0


def write_pictures(out: Path, n: int) -> list[str]:
    """compact.png, force_network.png/.vtp and, for n > 0, n stages in out/pictures (issue 17)."""
    from mpfem.render.series import final_pictures, picture_series

    files = final_pictures(out)
    if n:
        files.update(picture_series(out, n))
    return [str(Path(f).relative_to(out)) if isinstance(f, Path) else f"pictures/ ({len(f)} PNG)"
            for f in files.values()]


def picture_count(text: str) -> int:
    """--pictures N: a whole number >= 0 (checked before the run starts)."""
    import argparse

    try:
        n = int(text)
    except ValueError:
        n = -1
    if n < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= 0")
    return n


# -- mpfem calibrate hardening (the inverse problem of ch. 6; mpfem.compaction.hardening) -------
def register_hardening(subparsers) -> None:
    """Add ``hardening`` to ``mpfem calibrate`` (the calibrate parser comes from mpfem.fit._cli)."""
    from mpfem.fit._cli import calibrate_subparsers

    h = calibrate_subparsers(subparsers).add_parser(
        "hardening", help="identify the particle hardening table from a die curve (MPFEM runs)",
        description="Fit a monotone piecewise-linear hardening table so that MPFEM compaction of the packing "
                    "reproduces TARGET.csv; every residual evaluation is one compaction run.")
    h.add_argument("target", metavar="TARGET.csv", nargs="?", help="columns relative_density, axial_stress "
                   "(MPa, Cauchy, compressive positive), optional lateral_stress")
    h.add_argument("--thesis", action="store_true", help="fit the thesis's MPFEM closed-die curve (Appendix) "
                   "instead of a TARGET.csv")
    h.add_argument("--density-range", metavar="LO,HI", help="fit only the target rows with LO <= relative density "
                   "<= HI (e.g. the densities the packing reaches)")
    h.add_argument("--packing", help="packing folder or packing.json (default: the embedded default packing)")
    h.add_argument("--path", help="loading path of the target (default closed-die)")
    h.add_argument("--config", metavar="FILE", help="compaction file (as mpfem compact --config); its hardening "
                   "is the starting shape, its one [[step]] the path")
    h.add_argument("--rows", type=int, default=5, help="rows of the hardening table (default 5)")
    h.add_argument("--yield", dest="yield_stress", type=float, metavar="S", help="fix the initial yield stress (MPa)")
    h.add_argument("--workers", type=int, default=2, help="parallel runs (local processes), default 2")
    h.add_argument("--max-runs", type=int, default=40, help="run budget (default 40)")
    h.add_argument("--out", default=f"{DEFAULT_OUT}/hardening", help="output folder")
    h.add_argument("--json", action="store_true", help="print the result as JSON")
    h.set_defaults(func=_calibrate_hardening)


def _calibrate_hardening(args) -> int:
    from mpfem.compaction.hardening import (CompactionForward, config_hardening, identify_hardening, read_target,
                                            spec_from_config, thesis_closed_die_target)

    if bool(args.target) == args.thesis:
        raise InputError("TARGET.csv", "give a target file or --thesis, not both or neither")
    target = thesis_closed_die_target() if args.thesis else read_target(args.target)
    if args.density_range:
        try:
            lo, hi = (float(v) for v in args.density_range.split(","))
        except ValueError:
            raise InputError("--density-range", f"{args.density_range!r} is not LO,HI", "e.g. 0.68,0.97") from None
        target = target.within(lo, hi)
    spec = spec_from_config(args.config, packing=args.packing, path=args.path)
    forward = CompactionForward(spec, workers=args.workers)
    say = (lambda line: print(line, file=sys.stderr, flush=True))
    try:
        fit = identify_hardening(target, forward, rows=args.rows, yield_stress=args.yield_stress,
                                 initial=config_hardening(args.config), max_runs=args.max_runs, progress=say)
    finally:
        forward.close()
    files = fit.write(args.out)
    if args.json:
        print(json.dumps(fit.to_dict()))
    else:
        print(f"mpfem calibrate hardening: {fit.status} ({fit.message}); rms misfit {fit.rms_rel_error:.2%}, "
              f"max {fit.max_rel_error:.2%}; {fit.runs} runs, {fit.wall_s:.0f} s")
        print(f"{'eqps':>10} {'sigma_y MPa':>12}")
        for e, sy in fit.hardening:
            print(f"{e:>10.4g} {sy:>12.4g}")
        print(f"  table valid up to eqps {fit.eps_reached:.3g} (constant beyond); output in {args.out}/ "
              f"({', '.join(p.name for p in files.values())})")
    return 0 if fit.status == "converged" else 1
