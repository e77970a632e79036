"""Verification of equal-complementary-work tables (mpfem.post.equal_work)."""

from pathlib import Path

import numpy as np
import pytest

from mpfem.post import thesis_appendix_path

from mpfem.errors import InputError
from mpfem.post import (EQUAL_WORK_COLUMNS, box_measures, equal_work_table, paths_from_table, read_table,
                        write_equal_work_table)

THESIS_TABLE = thesis_appendix_path()  # the shipped copy of ../shared/data/thesis_appendix_kirchhoff.csv
MCC_DENSITY = 1.48e-9          # t/mm^3, fully dense microcrystalline cellulose (thesis §3.1)
ROUNDOFF = 1e-12               # relative


def thesis_rows():
    table = read_table(THESIS_TABLE)
    return table, [dict(zip(table.columns, row)) for row in table.rows]


def test_nearest_sampling_of_the_thesis_table_reproduces_its_own_rows():
    # The thesis picked, per path and level, the output frame nearest the level. Treating each
    # path's rows as its samples, 'nearest' sampling at the same levels must return those rows.
    table, rows = thesis_rows()
    paths = paths_from_table(table, MCC_DENSITY)
    levels = sorted({float(r["cwd_level"]) for r in rows})
    out = equal_work_table(paths, levels, MCC_DENSITY, method="nearest")
    assert len(out) == len(rows) == 77
    for got, want in zip(out, rows):
        assert got["test"] == want["test"]
        for col in EQUAL_WORK_COLUMNS:
            if col != "test":
                assert got[col] == pytest.approx(float(want[col]), rel=ROUNDOFF), (want, col)


def test_linear_sampling_at_a_sample_returns_it_and_between_samples_interpolates():
    table, rows = thesis_rows()
    iso = paths_from_table(table, MCC_DENSITY)["Iso"]
    w, th = iso["complementary_work"], iso["T_h"]
    at = equal_work_table({"Iso": iso}, [w[3]], MCC_DENSITY)[0]
    assert at["T_kh"] == pytest.approx(th[3], rel=ROUNDOFF)
    mid = equal_work_table({"Iso": iso}, [0.5 * (w[3] + w[4])], MCC_DENSITY)[0]
    assert mid["T_kh"] == pytest.approx(0.5 * (th[3] + th[4]), rel=ROUNDOFF)
    assert mid["cwd"] == pytest.approx(0.5 * (w[3] + w[4]), rel=ROUNDOFF)


def test_levels_outside_a_path_are_not_extrapolated():
    table, _ = thesis_rows()
    paths = paths_from_table(table, MCC_DENSITY)
    out = equal_work_table(paths, [1.0, 35.0, 80.0], MCC_DENSITY)   # the table spans ~5..70
    assert [r["cwd_level"] for r in out] == [35.0] * 7


def test_box_path_sampled_at_a_level_hits_the_closed_form_state():
    # Linear elastic isostatic path T = 3K E (per axis strain E): Ω̄ = 3 · ½ (3K E) E = 4.5 K E².
    # At level w the exact state is E* = sqrt(w / 4.5K), T_h = 3K E*. Linear interpolation of the
    # densely sampled path (h = 1e-4) between samples has error O(h^2) ~ 1e-8 relative.
    K = 500.0
    E = np.linspace(0.0, 0.2, 2001)
    strains = np.column_stack([E, E, E])
    L0 = np.ones(3)
    L = L0 * np.exp(-strains)
    J = np.prod(L, axis=1)
    F = (3 * K * strains / J[:, None]) * (J[:, None] / L)
    m = box_measures(L, F, solid_volume=0.55)
    level = 20.0
    row = equal_work_table({"Iso": m}, [level], MCC_DENSITY)[0]
    E_star = np.sqrt(level / (4.5 * K))
    assert row["T_kh"] == pytest.approx(3 * K * E_star, rel=1e-7)
    assert row["T_ke"] == pytest.approx(0.0, abs=1e-9)
    assert row["density"] == pytest.approx(0.55 * np.exp(3 * E_star) * MCC_DENSITY * 1e12, rel=1e-7)


def test_table_written_in_the_thesis_layout_reads_back_identically(tmp_path):
    table, rows = thesis_rows()
    paths = paths_from_table(table, MCC_DENSITY)
    out = equal_work_table(paths, [10.0, 20.0], MCC_DENSITY)
    f = write_equal_work_table(tmp_path / "t.csv", out)
    back = read_table(f)
    assert tuple(back.columns) == EQUAL_WORK_COLUMNS
    values, bad = back.numeric("T_kh")
    assert bad == []
    np.testing.assert_array_equal(values, [r["T_kh"] for r in out])


def test_missing_measure_is_named():
    with pytest.raises(InputError, match="relative_density"):
        equal_work_table({"p": {"complementary_work": [1.0], "T_e": [1.0], "T_h": [1.0]}}, [1.0], MCC_DENSITY)
