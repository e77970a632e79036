"""Run the whole suite: the same as ``mpfem bench`` (``--quick``, ``--json``, ``--size``, ``--only``)."""

from __future__ import annotations

import sys

from mpfem.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
