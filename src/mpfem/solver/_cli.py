"""``mpfem run SCENE.toml [--out DIR] [--json] [--strict]``."""

from __future__ import annotations

import json
import sys


def register(subparsers) -> None:
    p = subparsers.add_parser("run", help="run a scene file (TOML)",
                              description="Run an explicit simulation from a scene file and print its summary.")
    p.add_argument("scene", help="scene file (TOML)")
    p.add_argument("--out", help="output folder (default: the scene's [output] dir)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--strict", action="store_true", help="treat summary warnings as errors (exit 4)")
    p.set_defaults(func=_run)


def format_summary(summary: dict) -> str:
    """The run summary as aligned text lines, in the order a user reads them."""
    keys = [("steps", "steps"), ("dt", "time increment (s)"), ("dt_min", "smallest increment (s)"),
            ("elements", "elements"), ("nodes", "nodes"), ("added_mass_fraction", "added mass (fraction)"),
            ("energy_balance_error", "energy balance error"), ("max_ke_ie_ratio", "max ALLKE/ALLIE"),
            ("max_penetration", "max penetration (mm)"), ("min_element_quality", "worst element quality"),
            ("wall_s", "wall time (s)")]
    lines = []
    for key, label in keys:
        if key in summary and summary[key] is not None:
            v = summary[key]
            lines.append(f"  {label:<26} {v:.4g}" if isinstance(v, float) else f"  {label:<26} {v}")
    ctrl = summary.get("controlling_element")
    if ctrl:
        lines.append(f"  {'controlling element':<26} {ctrl['element']} of part {ctrl['part']!r}")
    for w in summary.get("warnings", []):
        lines.append(f"  warning: {w}")
    return "\n".join(lines)


def _run(args) -> int:
    from mpfem.scene import Scene

    scene = Scene.from_toml(args.scene)
    result = scene.simulation(out_dir=args.out).run()
    if args.json:
        print(json.dumps(result.summary, default=float))
    else:
        print(f"mpfem run {args.scene}")
        print(format_summary(result.summary))
        if result.files:
            print(f"  history written to {result.files['history']}")
    if args.strict and result.summary["warnings"]:
        print(f"mpfem: strict: {result.summary['warnings'][0]}", file=sys.stderr)
        return 4
    return 0
