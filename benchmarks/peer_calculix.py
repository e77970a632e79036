"""Side by side with CalculiX: the same elastic and J2 explicit tet4 problem (same mesh, same
number of increments, same time step) in ccx and in mpfem, in one run. Prints both wall times,
the cost per element-increment of each, their ratio (target: ccx / mpfem >= 10) and the
difference of the probe-node displacement.

    python benchmarks/peer_calculix.py [--tets 20000] [--increments 200] [--threads 1] [--json]

Needs ``ccx`` on the PATH: on Debian/Ubuntu ``apt-get install calculix-ccx``. Without it the
script says so and exits 0.
"""

from __future__ import annotations

import argparse

from _common import report


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tets", type=int, default=20_000)
    ap.add_argument("--increments", type=int, default=200)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from mpfem.perf.calculix import INSTALL_HINT, calculix_comparison, ccx_path

    if ccx_path() is None:
        print(f"skipped: ccx not found on the PATH; {INSTALL_HINT}")
        return 0
    report("peer_calculix", calculix_comparison(args.tets, args.increments, threads=args.threads), args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
