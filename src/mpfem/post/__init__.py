"""Macroscopic measures of compacted cells and equal-work tables (pure numpy).

Compressive stress and strain are positive throughout (compaction practice). See docs/post.md.

- :func:`box_measures` — strains, Cauchy/Kirchhoff stresses, J, relative density, work and
  complementary work per unit initial volume from box lengths and wall reactions.
- :func:`box_lengths`, :func:`hydrostatic`, :func:`effective` — the pieces.
- :func:`equal_work_table`, :func:`write_equal_work_table`, :func:`paths_from_table` — paths
  sampled at equal complementary work, in the thesis Appendix layout.
- :func:`read_table`, :func:`write_table` — the forgiving CSV reader/writer ``mpfem.fit`` reuses.
"""

from mpfem.post.equal_work import (EQUAL_WORK_COLUMNS, KG_PER_M3_PER_T_PER_MM3, equal_work_table, thesis_appendix_path,
                                   paths_from_table, write_equal_work_table)
from mpfem.post.macro import MEASURE_UNITS, box_lengths, box_measures, effective, hydrostatic
from mpfem.post.table import BadCell, Table, parse_table, read_table, write_table

__all__ = [
    "thesis_appendix_path",
    "box_measures", "box_lengths", "hydrostatic", "effective", "MEASURE_UNITS",
    "equal_work_table", "write_equal_work_table", "paths_from_table", "EQUAL_WORK_COLUMNS",
    "KG_PER_M3_PER_T_PER_MM3", "read_table", "parse_table", "write_table", "Table", "BadCell",
]
