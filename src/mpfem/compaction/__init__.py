"""Numerical compaction tests (thesis ch. 6-7): unit cell in six walls, strain paths, campaigns."""

from mpfem.compaction.cell import CompactionResult, CompactionSpec, CompactionTest
from mpfem.compaction.path import THESIS_PATHS, LoadingPath

__all__ = ["CompactionSpec", "CompactionTest", "CompactionResult", "LoadingPath", "THESIS_PATHS"]
