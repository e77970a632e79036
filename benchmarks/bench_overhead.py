"""Unused features cost nothing: the step of an elastic scene without contact and walls
through ``Simulation`` against the bare element loop (CPU time, one thread; target <= 5 %),
and the state memory per element of elastic parts (no plastic state) against J2 parts.

    python benchmarks/bench_overhead.py [--size 1.0] [--json]
"""

from __future__ import annotations

import argparse

from _common import report


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=float, default=1.0, help="1.0 = 100 k tets")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from mpfem.perf.suite import section_overhead

    report("overhead", section_overhead(args.size, False), args.json)


if __name__ == "__main__":
    main()
