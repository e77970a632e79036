"""mpfem: the multi-particle finite element method of powder compaction.

Public API: ``Scene``, ``run``, ``Result``, ``errors``, ``__version__``. Heavy optional libraries
(gmsh, trimesh, meshio, h5py, matplotlib, scikit-image, dask) are imported only by the features
that use them.
"""

from mpfem import errors
from mpfem.errors import InputError, InstabilityError

__version__ = "0.1.0"


def __getattr__(name):
    # Scene/run/Result live in modules that import numba; load them on first use.
    if name == "Scene":
        from mpfem.scene import Scene

        return Scene
    if name in ("run", "Result"):
        from mpfem.solver import simulation

        return getattr(simulation, name)
    raise AttributeError(f"module 'mpfem' has no attribute {name!r}")


__all__ = ["Scene", "run", "Result", "errors", "InputError", "InstabilityError", "__version__"]
