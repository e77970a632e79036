"""The shared CSV reader accepts real-world files and reports, rather than hides, bad cells."""

import pytest

from mpfem.errors import InputError
from mpfem.post import parse_table, read_table


def test_semicolon_bom_comments_blanks_and_short_rows():
    text = "\ufeff# exported by a test machine\n displacement ; force \n\n0.0;0\n0.01; 1.5\n0.02\n"
    t = parse_table(text)
    assert t.columns == ["displacement", "force"]
    d, bad_d = t.numeric("Displacement")             # header match ignores case
    f, bad_f = t.numeric("force")
    assert d.tolist() == [0.0, 0.01, 0.02]
    assert f[:2].tolist() == [0.0, 1.5]
    assert [(b.line, b.column, b.text) for b in bad_f] == [(6, "force", "")]
    assert bad_d == []


def test_non_numeric_cells_are_reported_with_their_file_line():
    t = parse_table("a,b\n1,2\nmm,N\n3,x4\n")
    _, bad = t.numeric("b")
    assert [(b.line, b.text) for b in bad] == [(3, "N"), (4, "x4")]


def test_missing_column_names_what_the_file_has_and_the_fix(tmp_path):
    f = tmp_path / "curve.csv"
    f.write_text("disp,F\n0,0\n")
    with pytest.raises(InputError) as err:
        read_table(f).require("displacement", "force")
    assert "'displacement', 'force'" in str(err.value) and "'disp', 'F'" in str(err.value)
    assert "--columns" in err.value.fix


def test_missing_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_table(tmp_path / "nope.csv")
