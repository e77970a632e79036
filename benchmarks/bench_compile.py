"""Compile time: a fresh process running a tiny scene that touches every kernel family, first
with an empty numba cache (cold start), then again with that cache (cache hit).

    python benchmarks/bench_compile.py [--json]
"""

from __future__ import annotations

import argparse

from _common import report


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from mpfem.perf.suite import section_compile

    report("compile", section_compile(1.0, False), args.json)


if __name__ == "__main__":
    main()
