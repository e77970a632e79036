"""Materials: parameter classes (validated once) and their numba kernels (``_kernels``)."""

from mpfem.material.base import J2, MATERIALS, Elastic

__all__ = ["Elastic", "J2", "MATERIALS"]
