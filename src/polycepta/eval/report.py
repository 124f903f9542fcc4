"""An :class:`EvalResult` as a terminal table, CSV and JSON.

Rows, everywhere: for each result set (in the order given), one row per sequence (sorted), then
its ``COMBINED`` row. Ratios are percentages; the table shows them with one decimal, CSV and
JSON keep full precision.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable
from pathlib import Path

from polycepta.eval.results import COMBINED, EvalResult
from polycepta.io.files import write_text_atomic

# The terminal table's columns (those the result has): the headline numbers of peers.md and
# the paper's tables. CSV and JSON hold every column.
TABLE_COLUMNS = (
    "HOTA",
    "DetA",
    "AssA",
    "AssP",
    "AssR",
    "LocA",
    "MOTA",
    "MOTP",
    "IDF1",
    "IDP",
    "IDR",
    "IDSW",
    "MT",
    "PT",
    "ML",
    "FP",
    "FN",
    "Frag",
)
_PERCENT_DECIMALS = 1  # as in peers.md and the MOTChallenge leaderboards
_MIN_WIDTH = 5  # metric columns are at least this wide, so "100.0" fits
_JSON_INDENT = 2


def rows(result: EvalResult) -> list[tuple[str, str, str, dict[str, float | int]]]:
    """(result set, sequence, protocol, values) in report order; COMBINED's protocol joins the
    protocols of all sequences."""
    all_protocols = "+".join(dict.fromkeys(result.protocols.values()))
    out = []
    for result_set in result.result_sets:
        for sequence in (*result.sequences, COMBINED):
            protocol = result.protocols.get(sequence, all_protocols)
            out.append((result_set, sequence, protocol, result.values[result_set][sequence]))
    return out


def format_value(value: float | int) -> str:
    """A count as is, a percentage with one decimal, a missing ratio as "-"."""
    if isinstance(value, int):
        return str(value)
    if not math.isfinite(value):
        return "-"
    return f"{value:.{_PERCENT_DECIMALS}f}"


def format_table(result: EvalResult, columns: Iterable[str] = TABLE_COLUMNS) -> str:
    """Fixed-width text table (no trailing newline); a rule separates result sets."""
    shown = [c for c in columns if c in result.columns]
    body = [
        [name, sequence, protocol, *(format_value(values[c]) for c in shown)]
        for name, sequence, protocol, values in rows(result)
    ]
    header = ["result set", "sequence", "protocol", *shown]
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]
    widths[3:] = [max(w, _MIN_WIDTH) for w in widths[3:]]

    def line(cells: list[str]) -> str:
        left = [cell.ljust(width) for cell, width in zip(cells[:3], widths[:3], strict=True)]
        right = [cell.rjust(width) for cell, width in zip(cells[3:], widths[3:], strict=True)]
        return "  ".join(left + right).rstrip()

    rule = "-" * len(line(header))
    out = [line(header), rule]
    for index, cells in enumerate(body):
        if index and cells[0] != body[index - 1][0]:
            out.append(rule)
        out.append(line(cells))
    return "\n".join(out)


def csv_text(result: EvalResult) -> str:
    """CSV: ``result_set,sequence,protocol,<every column>``, one line per row."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["result_set", "sequence", "protocol", *result.columns])
    for name, sequence, protocol, values in rows(result):
        writer.writerow([name, sequence, protocol, *(_plain(values[c]) for c in result.columns)])
    return buffer.getvalue()


def json_document(result: EvalResult) -> dict:
    """JSON-ready dict: columns, protocols, and results[set][sequence][column] (NaN -> null)."""
    return {
        "columns": list(result.columns),
        "protocols": dict(result.protocols),
        "results": {
            name: {
                sequence: {c: _plain(v) for c, v in values.items()}
                for sequence, values in by_seq.items()
            }
            for name, by_seq in result.values.items()
        },
    }


def json_text(result: EvalResult) -> str:
    return json.dumps(json_document(result), indent=_JSON_INDENT, allow_nan=False) + "\n"


def write_csv(result: EvalResult, path: Path | str) -> None:
    """Write :func:`csv_text` atomically (a reader never sees half a file)."""
    write_text_atomic(path, csv_text(result), encoding="utf-8")


def write_json(result: EvalResult, path: Path | str) -> None:
    """Write :func:`json_text` atomically."""
    write_text_atomic(path, json_text(result), encoding="utf-8")


def _plain(value: float | int) -> float | int | None:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
