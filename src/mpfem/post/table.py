"""One small, forgiving CSV reader and writer shared by ``mpfem.post`` and ``mpfem.fit``.

Lab curves, other codes' exports and hand-transcribed tables arrive with byte-order marks, stray
blanks, comment lines, semicolons instead of commas and the occasional non-numeric cell. The
reader accepts all of that, keeps every cell as text together with its line number in the file,
and lets the caller decide what a bad cell means: :meth:`Table.numeric` converts a column and
returns the cells it could not convert instead of failing or silently dropping them.

Nothing here knows about units; the callers document theirs.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from mpfem.errors import InputError

#: Delimiters the reader recognises, in order of preference when a header line is ambiguous.
DELIMITERS = (",", ";", "\t")
#: Lines whose first non-blank character is this are comments.
COMMENT = "#"


@dataclass(frozen=True, slots=True)
class BadCell:
    """A cell that could not be read as a number: file line number (1-based), column, text."""

    line: int
    column: str
    text: str


@dataclass(slots=True)
class Table:
    """Rows of text cells under a header.

    ``columns``: header names as written (stripped). ``rows``: one list of stripped cells per data
    row, padded with ``""`` to the header width. ``lines``: the 1-based line number in the file of
    each row (for messages). ``source``: the file name or ``"<text>"``.
    """

    columns: list[str]
    rows: list[list[str]]
    lines: list[int]
    source: str = "<text>"
    _index: dict[str, int] = field(default_factory=dict, repr=False)

    def __post_init__(self):
        self._index = {name.lower(): i for i, name in enumerate(self.columns)}

    def __len__(self) -> int:
        return len(self.rows)

    def has(self, column: str) -> bool:
        """Whether the table has ``column`` (header match ignores case and surrounding blanks)."""
        return column.strip().lower() in self._index

    def require(self, *columns: str, option: str = "--columns") -> None:
        """Raise ``InputError`` naming every column of ``columns`` that the header lacks."""
        missing = [c for c in columns if not self.has(c)]
        if missing:
            raise InputError(
                f"{self.source}: column {', '.join(repr(c) for c in missing)}",
                f"not in the header (the file has {', '.join(repr(c) for c in self.columns)})",
                f"rename the header or name your columns with {option}",
            )

    def text(self, column: str) -> list[str]:
        """The cells of ``column`` as text."""
        self.require(column)
        j = self._index[column.strip().lower()]
        return [row[j] for row in self.rows]

    def numeric(self, column: str) -> tuple[np.ndarray, list[BadCell]]:
        """Column ``column`` as float64, with NaN where a cell is empty or not a number.

        Returns the values and the list of cells that could not be read (also non-finite ones
        such as ``inf``), so the caller can report them by line.
        """
        values = np.full(len(self.rows), np.nan)
        bad: list[BadCell] = []
        for i, cell in enumerate(self.text(column)):
            try:
                x = float(cell)
            except ValueError:
                bad.append(BadCell(self.lines[i], column, cell))
                continue
            if not math.isfinite(x):
                bad.append(BadCell(self.lines[i], column, cell))
                continue
            values[i] = x
        return values, bad


def _sniff_delimiter(header: str) -> str:
    counts = {d: header.count(d) for d in DELIMITERS}
    best = max(DELIMITERS, key=lambda d: counts[d])
    return best if counts[best] > 0 else ","


def parse_table(text: str, source: str = "<text>") -> Table:
    """Parse CSV text with a header row (see :func:`read_table`)."""
    if text.startswith("\ufeff"):
        text = text[1:]
    raw_lines = text.splitlines()
    numbered = [(i + 1, line) for i, line in enumerate(raw_lines)
                if line.strip() and not line.lstrip().startswith(COMMENT)]
    if not numbered:
        raise InputError(source, "is empty (no header row)", "give a CSV file with a header row")
    delimiter = _sniff_delimiter(numbered[0][1])
    reader = csv.reader(io.StringIO("\n".join(line for _, line in numbered)), delimiter=delimiter)
    parsed = list(reader)
    columns = [c.strip() for c in parsed[0]]
    if any(not c for c in columns):
        raise InputError(f"{source}: header", f"has an empty column name ({parsed[0]!r})",
                         "give every column a name")
    width = len(columns)
    rows, lines = [], []
    for (line_no, _), cells in zip(numbered[1:], parsed[1:]):
        cells = [c.strip() for c in cells]
        if len(cells) > width and all(not c for c in cells[width:]):
            cells = cells[:width]
        cells += [""] * (width - len(cells))
        rows.append(cells)
        lines.append(line_no)
    return Table(columns, rows, lines, source)


def read_table(path: str | Path) -> Table:
    """Read a CSV file with a header row into a :class:`Table` of text cells.

    Accepts a UTF-8 byte-order mark, blank lines, ``#`` comment lines, ``,`` ``;`` or tab as the
    delimiter (taken from the header line), blanks around cells, and short rows (padded with
    empty cells). Raises ``InputError`` if the file is missing or has no header.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(str(path), "no such file", "check the path")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(str(path), f"is not UTF-8 text ({exc.reason})",
                         "save the file as UTF-8 CSV") from None
    return parse_table(text, source=str(path))


def parse_column_names(spec: str | None, defaults: Sequence[str], option: str) -> list[str]:
    """Turn a ``--columns A,B`` option into a list of names, defaulting to ``defaults``."""
    if spec is None:
        return list(defaults)
    names = [s.strip() for s in spec.split(",")]
    if len(names) != len(defaults) or any(not n for n in names):
        raise InputError(option, f"expected {len(defaults)} comma-separated names, got {spec!r}",
                         f"for example {option} {','.join(defaults)}")
    return names


def write_table(path: str | Path, columns: Sequence[str],
                rows: Iterable[Mapping[str, object] | Sequence[object]]) -> Path:
    """Write rows (mappings keyed by column, or sequences in column order) as CSV.

    Floats are written with ``repr`` precision so that reading the file back gives the same
    numbers.
    """
    p = Path(path)
    with p.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for row in rows:
            cells = [row[c] for c in columns] if isinstance(row, Mapping) else list(row)
            writer.writerow([repr(float(c)) if isinstance(c, (float, np.floating)) else c
                             for c in cells])
    return p
