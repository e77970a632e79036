"""Scaling and memory: the J2 tet4-anp box squeezed by two walls at 4 sizes (10 k ... 1 M tets),
each in a fresh process: wall and CPU time per step against elements (should be linear: the
log-log slope near 1), peak RSS per element (target <= 2 kB).

    python benchmarks/bench_scaling.py [--sizes 10000 100000 300000 1000000] [--steps 20] [--json]
"""

from __future__ import annotations

import argparse

from _common import report


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 300_000, 1_000_000])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    import numpy as np

    from mpfem.perf.suite import _child

    rows = [_child(["scaling", n, args.steps, args.threads]) for n in args.sizes]
    ne = np.array([r["elements"] for r in rows], float)
    slope = float(np.polyfit(np.log(ne), np.log([r["cpu_step_s"] for r in rows]), 1)[0]) if len(rows) > 1 else None
    report("scaling", {"rows": rows, "log_log_slope_cpu_time_vs_elements": slope,
                       "bytes_per_element_largest": rows[-1]["bytes_per_element"], "target_bytes_per_element": 2000},
           args.json)


if __name__ == "__main__":
    main()
