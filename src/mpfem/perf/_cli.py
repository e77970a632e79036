"""``mpfem bench [--quick] [--json] [--size S] [--only SECTION ...] [--out DIR]``,
``mpfem bench --scale [--sizes 27,216,1000] [--threads N] [--partial N=STEPS,...]
[--contact-mass-scaling on|off] [--narrow-phase all|active] [--json]`` and
``mpfem export inp SCENE.toml OUT.inp [--walls boundary|rigid] [--dt S]``."""

from __future__ import annotations

import json
import sys


def register(subparsers) -> None:
    p = subparsers.add_parser("bench", help="run the performance benchmark suite",
                              description="Run the benchmark suite (docs/performance.md) and print its figures.")
    p.add_argument("--quick", action="store_true", help="fewer repetitions and smaller problems (< 10 min)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout (progress on stderr)")
    p.add_argument("--size", type=float, default=1.0, help="scale of every problem size (default 1)")
    p.add_argument("--only", nargs="+", metavar="SECTION", help="run only these sections")
    p.add_argument("--out", help="folder for the per-section JSON files (default benchmarks/results)")
    p.add_argument("--scale", action="store_true",
                   help="instead of the suite: closed die to 0.85 on packings of 27, 216 and 1,000 particles "
                        "(mpfem.perf.scale; generated once and cached)")
    p.add_argument("--sizes", help="--scale: particle counts, comma-separated (default 27,216,1000)")
    p.add_argument("--threads", type=int, default=1, help="--scale: numba threads (default 1)")
    p.add_argument("--partial", metavar="N=STEPS,...",
                   help="--scale: run these sizes for STEPS steps only and extrapolate the full run")
    p.add_argument("--contact-mass-scaling", choices=("on", "off"), default=None,
                   help="--scale: mass added to the nodes in contact (default: the compaction default)")
    p.add_argument("--narrow-phase", choices=("all", "active"), default=None,
                   help="--scale: particle contact's narrow phase (default: the compaction default)")
    p.set_defaults(func=_bench)

    e = subparsers.add_parser("export", help="export a scene to another solver's input format",
                              description="Export a scene, e.g. as an Abaqus/CalculiX input deck.")
    e.add_argument("format", choices=["inp"], help="output format (inp: Abaqus/CalculiX deck)")
    e.add_argument("scene", help="scene file (TOML)")
    e.add_argument("out", help="output file (.inp)")
    e.add_argument("--walls", choices=["boundary", "rigid"], default="boundary",
                   help="walls as stiff boundaries on the touching nodes (CalculiX explicit) or as "
                        "rigid bodies with penalty contact (Abaqus)")
    e.add_argument("--dt", type=float, help="fixed increment (s); default: the scene's, else mpfem's first")
    e.set_defaults(func=_export)


def _bench(args) -> int:
    from mpfem.errors import InputError

    if args.scale:
        return _bench_scale(args)
    from mpfem.perf.suite import SECTIONS, run_suite

    sections = tuple(args.only) if args.only else SECTIONS
    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        raise InputError("bench.only", f"unknown section {bad[0]!r}", f"sections: {', '.join(SECTIONS)}")
    if not args.size > 0:
        raise InputError("bench.size", f"must be positive, got {args.size}")

    def progress(msg):
        print(msg, file=sys.stderr if args.json else sys.stdout, flush=True)

    summary = run_suite(quick=args.quick, size=args.size, sections=sections, out_dir=args.out, progress=progress)
    if args.json:
        print(json.dumps(summary, default=float))
    else:
        for key, value in summary.items():
            if key in ("targets", "notes"):
                continue
            print(f"{key:48s} {value:.4g}" if isinstance(value, float) else f"{key:48s} {value}")
        for line in summary["targets"]:
            print(line)
        for k, v in summary["notes"].items():
            print(f"  note {k}: {v}")
    return 0


def _bench_scale(args) -> int:
    from mpfem.errors import InputError
    from mpfem.perf.scale import SIZES, format_table, parse_sizes, run_scale

    sizes = parse_sizes(args.sizes) if args.sizes else SIZES
    if args.threads < 1:
        raise InputError("bench.threads", f"must be at least 1, got {args.threads}")
    partial = {}
    for item in (args.partial or "").split(","):
        if not item.strip():
            continue
        n, sep, steps = item.partition("=")
        if not sep or not n.strip().isdigit() or not steps.strip().isdigit() or int(steps) < 1:
            raise InputError("bench.partial", f"expected N=STEPS like 1000=300, got {item!r}")
        partial[int(n)] = int(steps)

    def progress(msg):
        print(msg, file=sys.stderr if args.json else sys.stdout, flush=True)

    cms = None if args.contact_mass_scaling is None else args.contact_mass_scaling == "on"
    out = run_scale(sizes, threads=args.threads, partial=partial, progress=progress, contact_mass_scaling=cms,
                    narrow_phase=args.narrow_phase)
    print(json.dumps(out, default=float) if args.json else format_table(out))
    return 0


def _export(args) -> int:
    from mpfem.io.inp import export_scene
    from mpfem.scene import Scene

    scene = Scene.from_toml(args.scene)
    info = export_scene(scene, args.out, walls_as=args.walls, dt=args.dt)
    print(f"wrote {args.out}: {info['nodes']} nodes, {info['elements']} C3D4 elements, {info['walls']} walls, "
          f"{info['increments']} increments of {info['dt']:.4g} s")
    return 0
