"""Strict parsing of delimited text tables that keeps the 1-based line number of every row.

The MOTChallenge and KITTI readers sit on top of this: it turns a file into an ``(N, c)`` float
array plus the line each row came from, so every later check can name the exact line.

Rules (the same on the fast and the slow path):
    * lines are split on ``\\n`` only (a trailing ``\\r`` is whitespace), so line numbers are the
      ones an editor shows;
    * blank lines (only spaces, tabs, ``\\r``) are skipped: an empty file is an empty table;
    * every row has the same number of fields, which must be one of ``allowed_columns``; the
      first row decides the count for the file;
    * a number is a plain decimal literal (``12``, ``-3.5``, ``.5``, ``1e-3``) with optional
      spaces or tabs around it; ``nan``/``inf``, literals beyond float64's range (``1e999``),
      ``1_000``, hex, non-ASCII digits and empty fields are errors;
    * a UTF-8 byte-order mark at the start of the file is ignored.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from polycepta.structures import InputError

# A file whose text only uses these characters cannot hold nan/inf or exotic literals, so the
# vectorised numpy conversion gives exactly what the strict per-field check would.
_PLAIN_NUMERIC_TEXT = re.compile(r"[0-9+\-.eE, \t\r\n]*")
NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NON_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
_FIELD_SPACE = " \t\r"
_UTF8_BOM = b"\xef\xbb\xbf"
# Integers above 2**53 are not exact in float64 (and ids/frames that big are corrupt anyway).
_LARGEST_EXACT_INTEGER = 2.0**53
# Longest field quoted back in an error message; longer ones are cut.
_QUOTE_LIMIT = 30


@dataclass(frozen=True)
class Rows:
    """A parsed table.

    Attributes:
        values: (N, c) float64, one row per non-blank line; text columns hold NaN.
        lines: (N,) int64, 1-based line number of each row in the file.
        text: {column: (N,) str array} for the columns parsed as text.
        n_columns: c, the field count of the file (0 for an empty file).
    """

    values: np.ndarray
    lines: np.ndarray
    text: dict[int, np.ndarray]
    n_columns: int

    def __len__(self) -> int:
        return len(self.lines)


def read_text(path: str | Path) -> str:
    """The UTF-8 text of a file; a missing, unreadable or non-UTF-8 file is an InputError."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(path, "file not found") from None
    except IsADirectoryError:
        raise InputError(path, "is a folder, expected a text file") from None
    except OSError as err:
        raise InputError(path, f"cannot read file ({err.strerror})") from None
    # Windows editors often start UTF-8 files with a byte-order mark; it carries no content.
    data = data.removeprefix(_UTF8_BOM)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise InputError(path, "not UTF-8 text", line) from None


def parse_rows(
    path: str | Path,
    text: str,
    allowed_columns: Collection[int],
    delimiter: str | None = ",",
    text_columns: Sequence[int] = (),
) -> Rows:
    """Parse ``text`` (the content of ``path``) into numbers, one row per non-blank line.

    Args:
        path: only used to name the file in errors.
        allowed_columns: the field counts a row may have.
        delimiter: field separator; ``None`` splits on runs of whitespace (KITTI).
        text_columns: 0-based columns kept as text instead of being parsed as numbers.
    Returns:
        Rows with ``values`` (N, c).
    Raises:
        InputError naming ``path`` and the 1-based line of the first bad row.
    """
    raw_lines = text.split("\n")
    kept = [i for i, line in enumerate(raw_lines) if line.strip(_FIELD_SPACE)]
    line_numbers = np.asarray(kept, dtype=np.int64) + 1
    rows = [raw_lines[i].split(delimiter) for i in kept]
    if not rows:
        return Rows(np.zeros((0, 0)), line_numbers, {c: np.zeros(0, str) for c in text_columns}, 0)

    n_columns = _check_column_counts(path, rows, line_numbers, allowed_columns)
    numeric_columns = [c for c in range(n_columns) if c not in set(text_columns)]

    if text_columns:
        fields = [row[c] for row in rows for c in numeric_columns]
    else:
        fields = [field for row in rows for field in row]
    numbers = _to_numbers(path, fields, line_numbers, numeric_columns)

    values = np.full((len(rows), n_columns), np.nan)
    values[:, numeric_columns] = numbers.reshape(len(rows), len(numeric_columns))
    text_values = {
        c: np.asarray([row[c].strip(_FIELD_SPACE) for row in rows]) for c in text_columns
    }
    return Rows(values, line_numbers, text_values, n_columns)


def _check_column_counts(
    path: str | Path, rows: list[list[str]], lines: np.ndarray, allowed: Collection[int]
) -> int:
    counts = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
    first = int(counts[0])
    if first not in allowed:
        raise InputError(path, f"{first} columns, expected {_describe_counts(allowed)}", lines[0])
    bad = np.flatnonzero(counts != first)
    if bad.size:
        i = bad[0]
        raise InputError(
            path,
            f"{counts[i]} columns, expected {first} like line {lines[0]}",
            int(lines[i]),
        )
    return first


def _describe_counts(allowed: Collection[int]) -> str:
    counts = sorted(allowed)
    if len(counts) > 2 and counts == list(range(counts[0], counts[-1] + 1)):
        return f"{counts[0]} to {counts[-1]}"
    return " or ".join(str(c) for c in counts)


def _to_numbers(
    path: str | Path, fields: list[str], lines: np.ndarray, numeric_columns: list[int]
) -> np.ndarray:
    """(len(fields),) float64; on any doubt falls back to a field-by-field check for the error."""
    if _PLAIN_NUMERIC_TEXT.fullmatch("".join(fields)):
        try:
            values = np.asarray(fields, dtype=np.float64)
        except ValueError:
            pass
        else:
            return _finite(path, values, fields, lines, numeric_columns)
    width = len(numeric_columns)
    for k, field in enumerate(fields):
        value = field.strip(_FIELD_SPACE)
        if NUMBER.fullmatch(value):
            continue
        row, col = divmod(k, width)
        column = numeric_columns[col] + 1
        if _NON_FINITE.fullmatch(value):
            message = f"column {column}: {value!r} is not a finite number"
        else:
            shown = value if len(value) <= _QUOTE_LIMIT else value[:_QUOTE_LIMIT] + "..."
            message = f"column {column}: expected a number, got {shown!r}"
        raise InputError(path, message, int(lines[row]))
    # Every field passed the strict pattern, which numpy always accepts.
    values = np.asarray([f.strip(_FIELD_SPACE) for f in fields], dtype=np.float64)
    return _finite(path, values, fields, lines, numeric_columns)


def _finite(
    path: str | Path,
    values: np.ndarray,
    fields: list[str],
    lines: np.ndarray,
    numeric_columns: list[int],
) -> np.ndarray:
    """``values`` (len(fields),) unchanged; a literal beyond float64's range (``1e999``, which
    parses as inf) is an InputError at its line."""
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        row, col = divmod(int(bad[0]), len(numeric_columns))
        value = fields[bad[0]].strip(_FIELD_SPACE)[:_QUOTE_LIMIT]
        message = f"column {numeric_columns[col] + 1}: {value!r} is out of the float64 range"
        raise InputError(path, message, int(lines[row]))
    return values


def first_bad_row(
    path: str | Path,
    lines: np.ndarray,
    bad: np.ndarray,
    describe: str | Callable[[int], str],
) -> None:
    """Raise an InputError at the first row where ``bad`` (N,) bool is set; no-op when none is.

    ``describe`` is the message, or builds it from the index of the first bad row.
    """
    hits = np.flatnonzero(bad)
    if hits.size == 0:
        return
    i = int(hits[0])
    text = describe(i) if callable(describe) else describe
    extra = f" ({hits.size} rows in all)" if hits.size > 1 else ""
    raise InputError(path, f"{text}{extra}", int(lines[i]))


def check_integer(path: str | Path, rows: Rows, column: int, name: str) -> np.ndarray:
    """Column ``column`` (0-based) as int64; a non-integer value is an InputError at its line."""
    values = rows.values[:, column]
    first_bad_row(
        path,
        rows.lines,
        # 2**53 + 1 parses to 2**53: from 2**53 on an integer may be another one.
        (values != np.round(values)) | (np.abs(values) >= _LARGEST_EXACT_INTEGER),
        lambda i: f"{name} must be an integer, got {values[i]:g}",
    )
    return values.astype(np.int64)


def check_frame_range(path: str | Path, lines: np.ndarray, frame: np.ndarray, length: int | None):
    """Frames must lie in 1..length (or just be >= 1 when the length is unknown)."""
    upper = length if length is not None else np.iinfo(np.int64).max
    span = f"1..{length}" if length is not None else ">= 1"
    first_bad_row(
        path,
        lines,
        (frame < 1) | (frame > upper),
        lambda i: f"frame {frame[i]} out of range {span}",
    )


def check_unique_ids(
    path: str | Path, lines: np.ndarray, frame: np.ndarray, track_id: np.ndarray
) -> None:
    """No id may appear twice in one frame; the error names the second occurrence."""
    if len(frame) < 2:
        return
    order = np.lexsort((lines, track_id, frame))
    same = (np.diff(frame[order]) == 0) & (np.diff(track_id[order]) == 0)
    if not same.any():
        return
    repeats = order[1:][same]
    i = int(repeats[np.argmin(lines[repeats])])
    first = int(order[:-1][same][np.argmin(lines[repeats])])
    raise InputError(
        path,
        f"id {track_id[i]} appears twice in frame {frame[i]} (first on line {lines[first]})",
        int(lines[i]),
    )
