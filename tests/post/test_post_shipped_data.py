"""The thesis table ships with mpfem as an unedited copy of the project's shared data file."""

from pathlib import Path

import pytest

from mpfem.post import read_table, thesis_appendix_path

SHARED = Path(__file__).resolve().parents[3] / "shared" / "data" / "thesis_appendix_kirchhoff.csv"


def test_shipped_thesis_table_has_77_rows_of_the_documented_columns():
    table = read_table(thesis_appendix_path())
    assert table.columns == ["cwd_level", "test", "cwd", "density", "T_ke", "T_kh", "sigma_e", "sigma_h"]
    assert len(table.rows) == 77


@pytest.mark.skipif(not SHARED.is_file(), reason="the project's shared/ folder is not beside this checkout")
def test_shipped_thesis_table_is_byte_identical_to_the_shared_file():
    assert thesis_appendix_path().read_bytes() == SHARED.read_bytes()
