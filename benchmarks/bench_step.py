"""Whole step on the default compaction scene: steps per second and the split between
elements, contact, walls and bookkeeping (wall clock and CPU time).

    python benchmarks/bench_step.py [--steps 400] [--threads 1] [--json]
"""

from __future__ import annotations

import argparse

from _common import report


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from mpfem.perf.step import step_benchmark

    report(f"step_{args.threads}", step_benchmark(steps=args.steps, threads=args.threads), args.json)


if __name__ == "__main__":
    main()
