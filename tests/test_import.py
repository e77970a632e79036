"""Leave out what a scene does not need: ``import mpfem`` loads no heavy optional library."""

import subprocess
import sys

HEAVY = ["gmsh", "trimesh", "meshio", "h5py", "matplotlib", "skimage", "dask", "tqdm", "numba"]


def test_import_mpfem_loads_no_optional_library():
    code = "import sys, mpfem; print(','.join(m for m in %r if m in sys.modules))" % HEAVY
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"import mpfem pulled in: {out.stdout.strip()}"


def test_cli_help_runs():
    out = subprocess.run([sys.executable, "-m", "mpfem", "--help"], capture_output=True, text=True)
    assert out.returncode == 0
    assert "mpfem" in out.stdout
