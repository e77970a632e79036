import sys

from mpfem.cli import main

sys.exit(main())
