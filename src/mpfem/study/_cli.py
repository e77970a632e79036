"""``mpfem verify CASE``: verification cases that report error against run time."""

from __future__ import annotations

import json

from mpfem.errors import InputError


def _sizes(text: str | None):
    if text is None:
        return None
    try:
        sizes = tuple(float(s) for s in text.split(","))
    except ValueError:
        raise InputError("--sizes", f"{text!r} is not a comma-separated list of mesh sizes (mm)") from None
    if any(s <= 0 for s in sizes):
        raise InputError("--sizes", "mesh sizes must be positive (mm)")
    return sizes


def register(subparsers) -> None:
    p = subparsers.add_parser("verify", help="verification cases: error against run time",
                              description="Run a verification case at several resolutions and report accuracy and cost.")
    p.add_argument("case", choices=["hertz", "hertz-pair"], help="which case")
    p.add_argument("--sizes", help="comma-separated contact mesh sizes (mm)")
    p.add_argument("--duration", type=float, default=1.0e-4, help="loading time (s), default 1e-4")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    p.set_defaults(func=_verify)


def _verify(args) -> int:
    sizes = _sizes(args.sizes)
    if args.case == "hertz":
        from mpfem.study.verify import DEFAULT_SIZES, hertz_rows

        rows = hertz_rows(sizes or DEFAULT_SIZES, duration=args.duration)
    else:
        from mpfem.contact.verify import hertz_pair_rows

        rows = hertz_pair_rows(sizes) if sizes else hertz_pair_rows()
    if args.json:
        print(json.dumps(rows, default=float))
        return 0
    cols = ["mesh_size", "elements", "steps", "wall_s", "force_rel_error", "rms_rel_error", "max_ke_ie_ratio"]
    print("  ".join(f"{c:>16}" for c in cols))
    for r in rows:
        print("  ".join(f"{r.get(c, float('nan')):>16.4g}" if isinstance(r.get(c), float) else f"{r.get(c)!s:>16}"
                        for c in cols))
    return 0
