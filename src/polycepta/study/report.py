"""The study as a fixed-width terminal table, a markdown file (for the README), JSON and CSV."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from pathlib import Path

import numpy as np

from polycepta.io.files import write_text_atomic
from polycepta.study.cross import CrossResult, class_name, transfer_gaps
from polycepta.study.metrics import GapMetrics, SimilarityStats
from polycepta.study.table import RowResult, StudyResult

DECIMALS = 3  # as the paper's Table I
LABEL_WIDTH = 30
NUMBER_WIDTH = 8
_JSON_INDENT = 2
MISSING = "-"
CSV_FIELDS = (
    "section",
    "key",
    "method",
    "trained_on",
    "tested_on",
    "gap",
    "epoch",
    "pairs",
    "switches",
    "switch_rate",
    "margin",
    "similarity",
    "p50_start",
    "p50_end",
    "p10_start",
    "p10_end",
    "window_objects",
    "start_pairs",
    "end_pairs",
)


def _num(value: float, decimals: int = DECIMALS) -> str:
    return MISSING if value is None or not math.isfinite(value) else f"{value:.{decimals}f}"


def _trend(start: float, end: float) -> str:
    """End value with the paper's arrow: up when it beats the start, down when it is worse."""
    if not (math.isfinite(start) and math.isfinite(end)):
        return _num(end)
    return f"{_num(end)} {'↑' if end > start else '↓' if end < start else '='}"


def _gap_cells(m: GapMetrics, arrows: bool) -> list[str]:
    end50 = _trend(m.start.p50, m.end.p50) if arrows else _num(m.end.p50)
    end10 = _trend(m.start.p10, m.end.p10) if arrows else _num(m.end.p10)
    rate = _num(100 * m.switch_rate, 1)
    return [
        str(m.pairs),
        _num(m.start.p50),
        end50,
        _num(m.start.p10),
        end10,
        _num(m.margin),
        str(m.switches),
        rate,
    ]


GAP_HEADERS = ("pairs", "P50 start", "P50 end", "P10 start", "P10 end", "margin", "IDSw", "IDSw %")


def _gap_title(result: StudyResult, gap: int) -> str:
    rows = [r for r in result.rows if gap in r.gaps]
    objects = rows[0].gaps[gap].window_objects if rows else 0
    return f"gap {gap} frame{'s' if gap > 1 else ''} (P50/P10 over {objects} long-lived objects)"


def format_table(result: StudyResult) -> str:
    """One fixed-width block per gap: method, selected epoch, then the Table I columns."""
    widths = [LABEL_WIDTH, 9, *([NUMBER_WIDTH] * len(GAP_HEADERS))]
    header = ["method", "epoch", *GAP_HEADERS]

    def line(cells: list[str]) -> str:
        first = cells[0].ljust(widths[0])
        return " ".join([first, *(c.rjust(w) for c, w in zip(cells[1:], widths[1:], strict=True))])

    blocks = []
    for gap in result.config.gaps:
        out = [_gap_title(result, gap), line(header), "-" * (sum(widths) + len(widths) - 1)]
        for row in result.rows:
            out.append(
                line([row.label[:LABEL_WIDTH], row.epoch_note, *_gap_cells(row.gaps[gap], False)])
            )
        blocks.append("\n".join(out))
    return "\n\n".join(blocks)


def _md_table(headers: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join(["---"] * len(headers)) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def _similarity_cells(s: SimilarityStats) -> list[str]:
    return [
        f"{_num(s.mean)} ± {_num(s.std)}",
        f"[{_num(s.min)}, {_num(s.max)}]",
        _num(s.at_frame),
        str(s.pairs),
    ]


def orthogonality_markdown(rows: list[RowResult], at: int) -> str:
    """The paper's orthogonality table over all co-present pairs: input features, then each
    Polycepta row's appearance states and estimates."""
    headers = ["feature stage", "method", "mean ± std", "range", f"at frame {at}", "pairs"]
    body = []
    raw = next((r for r in rows if r.key == "raw"), None)
    if raw is not None:
        body.append(["input features", raw.label, *_similarity_cells(raw.similarity["estimate"])])
    for stage, name in (("state", "appearance state"), ("estimate", "estimated appearance")):
        for r in rows:
            if "state" in r.similarity:
                body.append([name, r.label, *_similarity_cells(r.similarity[stage])])
    return _md_table(headers, body)


def cross_markdown(cross: CrossResult) -> str:
    a, b = cross.config.train_class, cross.config.test_class
    gaps = sorted(cross.entries[0].row.gaps)
    headers = ["method", "trained on", "epoch", "tested on"]
    for gap in gaps:
        headers += [f"pairs k={gap}", f"margin k={gap}", f"IDSw k={gap}"]
    body = []
    for e in cross.entries:
        cells = [e.row.label, MISSING if e.trained_on is None else class_name(e.trained_on)]
        cells += [e.row.epoch_note, class_name(e.tested_on)]
        for gap in gaps:
            m = e.row.gaps[gap]
            switches = f"{m.switches} ({_num(100 * m.switch_rate, 1)} %)" if m.pairs else MISSING
            cells += [str(m.pairs), _num(m.margin), switches]
        body.append(cells)
    parts = [
        f"### Cross-category: trained on class {class_name(a)}, tested on {class_name(b)}",
        "",
        _md_table(headers, body),
    ]
    gaps_b = transfer_gaps(cross)
    if gaps_b:
        parts += ["", "Transfer gap on the unseen class (full model, trained on B minus on A):"]
        for gap, g in gaps_b.items():
            parts.append(
                f"- k={gap}: margin {_num(g['reference_margin'])} (on B) vs "
                f"{_num(g['transfer_margin'])} (on A): drop {_num(g['margin_drop'])}; switch rate "
                f"{_num(100 * g['reference_switch_rate'], 1)} % vs "
                f"{_num(100 * g['transfer_switch_rate'], 1)} %"
            )
    parts += [f"- note: {n}" for n in cross.notes]
    return "\n".join(parts)


def format_markdown(
    result: StudyResult, cross: CrossResult | None = None, sequences: list[dict] | None = None
) -> str:
    config = result.config
    w = config.windows
    train = config.train
    parts = [
        "## Appearance-quality study (paper, Table I)",
        "",
        f"{result.train_objects} training objects (first halves), {result.validation_objects} "
        f"held-out objects (second halves); every trained row: {train.epochs} epochs, seed "
        f"{train.seed}, sampler {train.sampler}, lr {train.lr:g}, selection "
        f"`{config.select}` (validation gaps {list(train.validation_gaps)}). "
        f"Took {result.seconds:.0f} s.",
        "",
        "- similarity: cosine of the estimate made at frame t and the true appearance at "
        "t + k; margin = D1 - D2 (mean); IDSw = appearance-only switches (a true appearance "
        "closest to another co-present object's estimate).",
        f"- start: lifetime < {w.start_lifetime} frames; end: lifetime >= {w.end_lifetime} "
        f"frames (lifetime = frames since the object's first appearance in its half); "
        + (
            f"P50/P10 over the objects spanning >= {w.end_lifetime} frames."
            if w.long_lived_only
            else "P50/P10 over all objects."
        ),
        "- epoch: the evaluated epoch of the trained rows; "
        + (
            f"`0/N = raw` means the selection (`select_by={train.select_by}`) kept the identity "
            "initialisation, identical to the raw embedding. Selection uses these same "
            "held-out halves (as `polycepta train` does), which favours the trained rows."
            if config.select == "best"
            else "the last epoch, no selection on the held-out halves."
        ),
    ]
    if sequences:
        seqs = ", ".join(
            f"{s['name']} ({s.get('train', {}).get('objects', 0)}/"
            f"{s.get('validation', {}).get('objects', 0)})"
            for s in sequences
        )
        parts += [f"- sequences (training/held-out objects): {seqs}"]
    for gap in config.gaps:
        body = [[r.label, r.epoch_note, *_gap_cells(r.gaps[gap], True)] for r in result.rows]
        parts += [
            "",
            f"### {_gap_title(result, gap)}",
            "",
            _md_table(["method", "epoch", *GAP_HEADERS], body),
        ]
    if any("state" in r.similarity for r in result.rows):
        parts += [
            "",
            "### Cosine between co-present objects (paper: orthogonality table)",
            "",
            orthogonality_markdown(result.rows, config.similarity_at),
        ]
    if cross is not None:
        parts += ["", cross_markdown(cross)]
    return "\n".join(parts) + "\n"


def _plain(value):
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return _plain(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def _row_json(row: RowResult) -> dict:
    return {**_plain(row), "epoch": row.epoch_note}


def json_document(
    result: StudyResult, cross: CrossResult | None = None, sequences: list[dict] | None = None
) -> dict:
    return {
        "config": _plain(result.config),
        "train_objects": result.train_objects,
        "validation_objects": result.validation_objects,
        "seconds": result.seconds,
        "sequences": sequences or [],
        "rows": [_row_json(r) for r in result.rows],
        "cross_category": None
        if cross is None
        else {
            "config": _plain(cross.config),
            "counts": _plain(cross.counts),
            "entries": [
                {"trained_on": e.trained_on, "tested_on": e.tested_on, "row": _row_json(e.row)}
                for e in cross.entries
            ],
            "transfer_gaps": _plain(transfer_gaps(cross)),
            "notes": cross.notes,
        },
    }


def _csv_row(section: str, row: RowResult, m: GapMetrics, trained_on, tested_on) -> dict:
    """One CSV line; a missing value (NaN) is an empty cell."""
    values = {
        "section": section,
        "key": row.key,
        "method": row.label,
        "trained_on": trained_on,
        "tested_on": tested_on,
        "gap": m.gap,
        "epoch": row.epoch_note,
        "pairs": m.pairs,
        "switches": m.switches,
        "switch_rate": m.switch_rate,
        "margin": m.margin,
        "similarity": m.similarity,
        "p50_start": m.start.p50,
        "p50_end": m.end.p50,
        "p10_start": m.start.p10,
        "p10_end": m.end.p10,
        "window_objects": m.window_objects,
        "start_pairs": m.start.pairs,
        "end_pairs": m.end.pairs,
    }
    return {
        k: "" if isinstance(v, float) and not math.isfinite(v) else v for k, v in values.items()
    }


def csv_text(result: StudyResult, cross: CrossResult | None = None) -> str:
    """One line per (method, gap); cross-category lines carry the classes."""
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=CSV_FIELDS, lineterminator="\n")
    writer.writeheader()
    for row in result.rows:
        for m in row.gaps.values():
            writer.writerow(_csv_row("study", row, m, "", ""))
    for e in cross.entries if cross is not None else []:
        for m in e.row.gaps.values():
            trained = "" if e.trained_on is None else e.trained_on
            writer.writerow(_csv_row("cross_category", e.row, m, trained, e.tested_on))
    return out.getvalue()


def write_reports(
    out: Path,
    result: StudyResult,
    cross: CrossResult | None = None,
    sequences: list[dict] | None = None,
) -> list[Path]:
    """study.md, study.json and study.csv into ``out``; returns the paths written."""
    out = Path(out)
    files = {
        out / "study.md": format_markdown(result, cross, sequences),
        out / "study.json": json.dumps(
            json_document(result, cross, sequences), indent=_JSON_INDENT, allow_nan=False
        )
        + "\n",
        out / "study.csv": csv_text(result, cross),
    }
    for path, text in files.items():
        write_text_atomic(path, text, encoding="utf-8")
    return list(files)
