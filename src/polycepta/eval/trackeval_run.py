"""Running TrackEval: the strict readers' rows written into its folder layout, its datasets
and metrics run quietly, and its per-sequence fields collected into an :class:`EvalResult`."""

from __future__ import annotations

import contextlib
import io
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from polycepta.eval.results import (
    COLUMNS,
    COMBINED,
    KITTI,
    KITTI_LABEL_DIR,
    KITTI_SPLIT,
    Column,
    EvalResult,
    GtSequence,
)
from polycepta.io.kitti import checked_boxes
from polycepta.io.mot import read_gt, read_results
from polycepta.io.rows import check_integer, check_unique_ids, first_bad_row, parse_rows, read_text
from polycepta.structures import BoxTable, PolyceptaError

# TrackEval's datasets package prints an import error for its optional BURST dataset (pycocotools
# is not installed, and not needed): keep that off the user's terminal.
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    import trackeval
    from trackeval.utils import TrackEvalException

MATCH_IOU = 0.5  # CLEAR / Identity match threshold: the MOTChallenge and KITTI standard
# KITTI rows: frame id type truncated occluded alpha x1 y1 x2 y2 h w l x y z ry [score]; TrackEval
# reads columns up to y2 (10th) and the score (18th) when there is one.
_KITTI_COLUMNS = tuple(range(10, 19))
_KITTI_TYPE_COLUMN = 2
_KITTI_TYPES = (
    "car",
    "van",
    "truck",
    "pedestrian",
    "person",
    "cyclist",
    "tram",
    "misc",
    "dontcare",
)
# "%.17g" prints any float64 so that it parses back to the same value: TrackEval scores the
# boxes exactly as read.
_EXACT = "%.17g"

_QUIET_EVAL_CONFIG = {
    "USE_PARALLEL": False,
    "BREAK_ON_ERROR": True,
    "LOG_ON_ERROR": None,  # its default appends a log inside site-packages
    "PRINT_RESULTS": False,
    "PRINT_ONLY_COMBINED": False,
    "PRINT_CONFIG": False,
    "TIME_PROGRESS": False,  # also keeps TrackEval's module-global timing switch off
    "DISPLAY_LESS_PROGRESS": True,
    "OUTPUT_SUMMARY": False,
    "OUTPUT_EMPTY_CLASSES": False,
    "OUTPUT_DETAILED": False,
    "PLOT_CURVES": False,
}


# --- rows for TrackEval --------------------------------------------------------------------


def mot_result_lines(table: BoxTable) -> list[str]:
    """``frame,id,left,top,w,h,score,-1,-1,-1`` lines, exact; (N,) rows of a result table.

    Columns 8-10 are written as -1 whatever the input had: MotChallenge2DBox takes column 8 as
    a class and refuses results with a class above 1 (pedestrian).
    """
    left_top_w_h = table.xywh
    values = np.column_stack([table.frame, table.track_id, left_top_w_h, table.score])
    return [f"{line},-1,-1,-1" for line in _joined(values, ",")]


def mot_gt_lines(table: BoxTable) -> list[str]:
    """``frame,id,left,top,w,h,consider,class,visibility`` lines, exact; (N,) rows of gt."""
    values = np.column_stack(
        [table.frame, table.track_id, table.xywh, table.score, table.cls, table.visibility]
    )
    return _joined(values, ",")


def _joined(values: np.ndarray, delimiter: str, text: Mapping[int, np.ndarray] | None = None):
    """(N, c) numbers (and text columns replacing some) -> N lines."""
    cells = np.char.mod(_EXACT, values).astype(object)
    for column, strings in (text or {}).items():
        cells[:, column] = strings
    return [delimiter.join(row) for row in cells.tolist()]


def _kitti_lines(path: Path, length: int | None) -> tuple[list[str], int]:
    """Checked rows of a KITTI tracking label or result file, and its last frame (-1: empty)."""
    rows = parse_rows(
        path, read_text(path), _KITTI_COLUMNS, delimiter=None, text_columns=(_KITTI_TYPE_COLUMN,)
    )
    if not len(rows):
        return [], -1
    written = rows.text[_KITTI_TYPE_COLUMN]
    types = np.char.lower(written)
    first_bad_row(
        path,
        rows.lines,
        ~np.isin(types, _KITTI_TYPES),
        lambda i: (
            f"object type {str(written[i])!r} (column 3) is not one of "
            f"{', '.join(_KITTI_TYPES)} (any case)"
        ),
    )
    frame = check_integer(path, rows, 0, "frame")
    ids = check_integer(path, rows, 1, "id")
    checked_boxes(path, rows)
    last = np.iinfo(np.int64).max if length is None else length - 1
    first_bad_row(
        path,
        rows.lines,
        (frame < 0) | (frame > last),
        lambda i: f"frame {frame[i]} out of range 0..{last}",
    )
    # TrackEval scores each class on its own and drops negative ids (DontCare regions).
    tracked = ids >= 0
    type_index = np.unique(types, return_inverse=True)[1]
    per_type_id = ids * len(_KITTI_TYPES) + type_index
    check_unique_ids(path, rows.lines[tracked], frame[tracked], per_type_id[tracked])
    return _joined(rows.values, " ", {_KITTI_TYPE_COLUMN: types}), int(frame.max())


def write_lines(path: Path, lines: list[str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(line + "\n" for line in lines))


# --- running TrackEval ---------------------------------------------------------------------


def evaluate_group(
    root: Path,
    group: list[GtSequence],
    result_files: Mapping[str, Mapping[str, Path | None]],
    families: tuple[str, ...],
    kitti_class: str,
) -> dict[str, dict[str, dict]]:
    """Lay out one protocol's sequences for TrackEval and run it: set -> seq -> family -> fields.

    Result sets become tracker folders ``s0, s1, ...`` so that any name is a valid tracker.
    """
    trackers = {f"s{i}": name for i, name in enumerate(result_files)}
    files = {
        seq.name: {t: result_files[name][seq.name] for t, name in trackers.items()} for seq in group
    }
    common = {
        "GT_FOLDER": str(root / "gt"),
        "TRACKERS_FOLDER": str(root / "trackers"),
        "OUTPUT_FOLDER": str(root / "output"),
        "TRACKERS_TO_EVAL": list(trackers),
        "TRACKER_SUB_FOLDER": "",
        "OUTPUT_SUB_FOLDER": "",
        "PRINT_CONFIG": False,
    }
    if group[0].protocol == KITTI:
        lengths = _lay_out_kitti(root, group, files)
        config = {**common, "CLASSES_TO_EVAL": [kitti_class], "SPLIT_TO_EVAL": KITTI_SPLIT}
        make_dataset, cls = trackeval.datasets.Kitti2DBox, kitti_class
    else:
        lengths = _lay_out_mot(root, group, files)
        config = {
            **common,
            "BENCHMARK": group[0].protocol,
            "CLASSES_TO_EVAL": ["pedestrian"],
            "SKIP_SPLIT_FOL": True,
            "SEQ_INFO": lengths,
            "DO_PREPROC": True,
        }
        make_dataset, cls = trackeval.datasets.MotChallenge2DBox, "pedestrian"
    raw = _run_quietly(make_dataset, config, families, list(lengths))
    return {trackers[t]: {seq: per_seq[seq][cls] for seq in lengths} for t, per_seq in raw.items()}


def _lay_out_mot(
    root: Path, group: list[GtSequence], files: Mapping[str, Mapping[str, Path | None]]
) -> dict[str, int]:
    """Checked copies in MotChallenge2DBox's layout (SKIP_SPLIT_FOL); returns seq -> length."""
    for seq in group:
        # Unclipped, as TrackEval would read gt.txt itself (and as the peers were scored).
        gt = read_gt(seq.gt_file, seq.info, clip=False)
        write_lines(root / "gt" / seq.name / "gt" / "gt.txt", mot_gt_lines(gt))
        for tracker, path in files[seq.name].items():
            table = read_results(path, seq.info) if path else BoxTable.empty()
            write_lines(root / "trackers" / tracker / f"{seq.name}.txt", mot_result_lines(table))
    return {seq.name: seq.length for seq in group}


def _lay_out_kitti(
    root: Path, group: list[GtSequence], files: Mapping[str, Mapping[str, Path | None]]
) -> dict[str, int]:
    """Checked copies in Kitti2DBox's layout (label_02, seqmap); returns seq -> length."""
    lengths = {}
    for seq in group:
        lines, last_frame = _kitti_lines(seq.gt_file, seq.length)
        write_lines(root / "gt" / KITTI_LABEL_DIR / f"{seq.name}.txt", lines)
        for tracker, path in files[seq.name].items():
            lines, last = _kitti_lines(path, seq.length) if path else ([], -1)
            write_lines(root / "trackers" / tracker / f"{seq.name}.txt", lines)
            last_frame = max(last_frame, last)
        lengths[seq.name] = seq.length or last_frame + 1
    write_lines(
        root / "gt" / f"evaluate_tracking.seqmap.{KITTI_SPLIT}",
        [f"{name} empty 000000 {length:06d}" for name, length in lengths.items()],
    )
    return lengths


def _metric_objects(families: Iterable[str]) -> list:
    threshold = {"THRESHOLD": MATCH_IOU, "PRINT_CONFIG": False}
    make = {
        "HOTA": lambda: trackeval.metrics.HOTA(),
        "CLEAR": lambda: trackeval.metrics.CLEAR(dict(threshold)),
        "Identity": lambda: trackeval.metrics.Identity(dict(threshold)),
        "Count": lambda: trackeval.metrics.Count(),
    }
    return [make[f]() for f in families]


def _run_quietly(make_dataset, config: dict, families: tuple[str, ...], seq_names: list[str]):
    """TrackEval's raw output for one dataset, its printing contained; errors -> PolyceptaError.

    Returns tracker -> seq -> class -> family -> fields (TrackEval's nesting).
    """
    captured = io.StringIO()
    try:
        with contextlib.redirect_stdout(captured), contextlib.redirect_stderr(captured):
            dataset = make_dataset(config)
            evaluator = trackeval.Evaluator(dict(_QUIET_EVAL_CONFIG))
            output, _ = evaluator.evaluate([dataset], _metric_objects(families))
    except TrackEvalException as exc:
        raise PolyceptaError(
            f"TrackEval could not score {', '.join(seq_names)}: {' '.join(str(exc).split())}"
        ) from None
    return output[dataset.get_name()]


# --- collecting ----------------------------------------------------------------------------


def collect(
    per_sequence: dict[str, dict[str, dict[str, dict]]],
    sequences: list[GtSequence],
    families: tuple[str, ...],
    kitti_class: str | None,
) -> EvalResult:
    """Per-sequence TrackEval fields -> :class:`EvalResult`, combining over all sequences."""
    names = sorted(s.name for s in sequences)
    all_families = (*families, "Count")
    metric_of = dict(zip(all_families, _metric_objects(all_families), strict=True))
    columns = tuple(c for c in COLUMNS if c.family in all_families)
    values: dict[str, dict[str, dict[str, float | int]]] = {}
    for result_set, by_seq in per_sequence.items():
        fields = {seq: by_seq[seq] for seq in names}
        fields[COMBINED] = {
            family: metric.combine_sequences({seq: by_seq[seq][family] for seq in names})
            for family, metric in metric_of.items()
        }
        values[result_set] = {seq: _row(f, columns) for seq, f in fields.items()}
    protocol_of = {s.name: s.protocol for s in sequences}
    suffix = f"-{kitti_class}" if kitti_class else ""
    return EvalResult(
        values=values,
        columns=tuple(c.name for c in columns),
        protocols={name: protocol_of[name] + suffix for name in names},
    )


def _row(fields: dict[str, dict], columns: tuple[Column, ...]) -> dict[str, float | int]:
    """One sequence's TrackEval fields -> column values; HOTA's per-alpha arrays are averaged,
    as TrackEval's own summaries do."""
    row: dict[str, float | int] = {}
    for column in columns:
        value = float(np.mean(fields[column.family][column.field]))
        row[column.name] = 100.0 * value if column.percent else round(value)
    return row
