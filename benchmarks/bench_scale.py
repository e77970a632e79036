"""Speed at scale (issue 15): closed die to relative density 0.85 on packings of 27, 216 and
1,000 particles (``mpfem packing --n N``, generated once and cached in results/packings/), one
fresh process per size; prints per packing particles, tets, steps, dt, wall time, all-in ns per
element-step (and the element kernel's share of it), contact share, memory per element and
ALLKE/ALLIE, then the issue's targets (met, or missed by how much) and the log-log slope of the
contact time against the surface nodes. The same as ``mpfem bench --scale``.

    python benchmarks/bench_scale.py [--sizes 27,216,1000] [--threads 1] [--partial 1000=300]
        [--contact-mass-scaling on|off] [--narrow-phase all|active] [--json]

``--partial N=STEPS`` runs that size for STEPS steps only and extrapolates the full run
(labelled so). See ``mpfem.perf.scale`` for the method and docs/performance.md for figures.
"""

from __future__ import annotations

import argparse
import json
import sys

from _common import RESULTS


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="27,216,1000")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--partial", default="", help="N=STEPS,...: partial runs, extrapolated")
    ap.add_argument("--contact-mass-scaling", choices=("on", "off"), default=None,
                    help="mass added to the nodes in contact (default: the compaction default)")
    ap.add_argument("--narrow-phase", choices=("all", "active"), default=None,
                    help="particle contact's narrow phase (default: the compaction default)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from mpfem.perf.scale import format_table, parse_sizes, run_scale

    partial = {int(n): int(s) for n, s in (p.split("=") for p in args.partial.split(",") if p)}
    cms = None if args.contact_mass_scaling is None else args.contact_mass_scaling == "on"
    out = run_scale(parse_sizes(args.sizes), threads=args.threads, partial=partial, contact_mass_scaling=cms,
                    narrow_phase=args.narrow_phase,
                    progress=lambda m: print(m, file=sys.stderr, flush=True))
    print(json.dumps(out, indent=1, default=float) if args.json else format_table(out))
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"scale_{args.threads}.json").write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
