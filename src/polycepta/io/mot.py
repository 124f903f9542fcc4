"""MOTChallenge files: ground truth, detections, tracker results, sequences.

``seqinfo.ini`` is read and written by :mod:`polycepta.io.seqinfo` (its names are re-exported
here).

File formats (comma separated, one box per line, frames 1-based, boxes ``left, top, w, h``):

* ground truth, decided per file by its column count:
    - 9 columns, MOT16/17/20: ``frame, id, left, top, w, h, consider, class, visibility``;
    - 10 columns, MOT15: ``frame, id, left, top, w, h, consider, x, y, z`` (world coordinates,
      ignored); class is taken as 1 (pedestrian) and visibility as 1.
  ``consider`` (0/1) goes to ``BoxTable.score``. Ids must be >= 0 and unique within a frame.
* detections, 7 to 10 columns: ``frame, id, left, top, w, h, score, ...``; the id column must be
  an integer (normally -1) and is replaced by -1; ``cls`` is -1 and ``visibility`` 1.
* tracker results, 7 to 10 columns: ``frame, id, left, top, w, h, score, ...``, written as
  ``frame, id, left, top, w, h, score, -1, -1, -1``.

Checks (each failure is an :class:`InputError` naming the file and the 1-based line): column
count, numbers, finiteness, integer frame and id, frame in ``1..seqLength`` when the sequence is
known, width and height > 0 for ground truth and detections (a zero-size box is a broken
annotation) and >= 0 for results (a tracker may legitimately shrink a box to nothing).

Clipping: when ``info`` is given, ground-truth and detection boxes are clipped to the image
``[0, width] x [0, height]``. A box left with zero area (entirely outside) is dropped and the
drop is reported with a :class:`BoxesOutsideImageWarning` (count and first line). Results are
never clipped: they are scored as written.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Literal

import numpy as np

from polycepta.io.files import write_text_atomic
from polycepta.io.rows import (
    Rows,
    check_frame_range,
    check_integer,
    check_unique_ids,
    first_bad_row,
    parse_rows,
    read_text,
)
from polycepta.io.scores import (
    ScoreRule,
    apply_score_rule,
    auto_score_rule,
    resolve_score_rule,
)
from polycepta.io.seqinfo import SEQINFO_KEYS, read_seqinfo, write_seqinfo
from polycepta.structures import BoxTable, InputError, Sequence, SequenceInfo

PEDESTRIAN = 1  # MOTChallenge class of pedestrians; MOT15 only annotates pedestrians.
GT_COLUMNS = {9: "mot16", 10: "mot15"}
DETECTION_COLUMNS = range(7, 11)
RESULT_COLUMNS = range(7, 11)
# Decimals written: boxes to 1/100 px (well below annotation accuracy), scores and visibility to
# 1/1000 (finer than any threshold anyone sets); fixed so equal tables give identical bytes.
BOX_DECIMALS = 2
SCORE_DECIMALS = 3

__all__ = [
    "BOX_DECIMALS",
    "DETECTION_COLUMNS",
    "GT_COLUMNS",
    "PEDESTRIAN",
    "RESULT_COLUMNS",
    "SCORE_DECIMALS",
    "SEQINFO_KEYS",
    "BoxesOutsideImageWarning",
    "ScoreRule",
    "apply_score_rule",
    "auto_score_rule",
    "clip_boxes",
    "clip_to_image",
    "find_sequences",
    "format_rows",
    "gt_format",
    "load_sequence",
    "read_detections",
    "read_gt",
    "read_results",
    "read_seqinfo",
    "warn_outside",
    "write_detections",
    "write_gt",
    "write_results",
    "write_seqinfo",
]


class BoxesOutsideImageWarning(UserWarning):
    """Boxes lying entirely outside the image were dropped while reading a file."""


# --------------------------------------------------------------------------- clipping


def clip_boxes(box: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Clip (N, 4) x1, y1, x2, y2 boxes to ``[0, width] x [0, height]``.

    Returns:
        the clipped (N, 4) boxes and the (N,) bool mask of boxes left with zero area.
    """
    high = np.array([width, height, width, height], dtype=np.float64)
    clipped = np.clip(box, 0.0, high)
    outside = (clipped[:, 2] <= clipped[:, 0]) | (clipped[:, 3] <= clipped[:, 1])
    return clipped, outside


def clip_to_image(table: BoxTable, width: int, height: int) -> tuple[BoxTable, np.ndarray]:
    """Clip a table's boxes to the image and drop the rows left with zero area.

    Returns:
        the clipped table and the (N,) bool mask of the dropped rows of the input.
    """
    box, outside = clip_boxes(table.box, width, height)
    return replace(table, box=box, _frame_index=None).select(~outside), outside


def warn_outside(path: Path, lines: np.ndarray, outside: np.ndarray, info: SequenceInfo) -> None:
    """Report dropped boxes (``outside`` (N,) bool, ``lines`` (N,)) with a warning that points
    at the caller of the reader calling this."""
    if outside.any():
        first = int(lines[np.flatnonzero(outside)[0]])
        warnings.warn(
            BoxesOutsideImageWarning(
                f"{path}: dropped {int(outside.sum())} boxes lying entirely outside the "
                f"{info.width}x{info.height} image (first on line {first})"
            ),
            stacklevel=3,
        )


# --------------------------------------------------------------------------- readers


def _boxes(path: Path, rows: Rows, min_size: float | None) -> np.ndarray:
    """(N, 4) x1, y1, x2, y2 from columns 3-6; sizes must be > 0 (min_size None) or >= 0."""
    xywh = rows.values[:, 2:6]
    size = xywh[:, 2:4]
    if min_size is None:
        bad = (size <= 0).any(axis=1)
        rule = "> 0"
    else:
        bad = (size < min_size).any(axis=1)
        rule = f">= {min_size:g}"
    first_bad_row(
        path,
        rows.lines,
        bad,
        lambda i: f"box width and height must be {rule}, got {size[i, 0]:g} x {size[i, 1]:g}",
    )
    box = xywh.copy()
    with np.errstate(over="ignore"):  # reported as an InputError just below
        box[:, 2:] += box[:, :2]
    first_bad_row(
        path,
        rows.lines,
        ~np.isfinite(box).all(axis=1),
        "box right or bottom edge (left + width, top + height) overflows float64",
    )
    return box


def _frames(path: Path, rows: Rows, info: SequenceInfo | None) -> np.ndarray:
    frame = check_integer(path, rows, 0, "frame")
    check_frame_range(path, rows.lines, frame, info.length if info is not None else None)
    return frame


def _ids(path: Path, rows: Rows, frame: np.ndarray, what: str) -> np.ndarray:
    track_id = check_integer(path, rows, 1, "id")
    hint = " (is this a detection file?)" if what == "ground truth" else ""
    first_bad_row(
        path, rows.lines, track_id < 0, lambda i: f"{what} id must be >= 0, got {track_id[i]}{hint}"
    )
    check_unique_ids(path, rows.lines, frame, track_id)
    return track_id


def gt_format(n_columns: int) -> str:
    """The ground-truth layout of a file with ``n_columns``: "mot16" (9, also MOT17/20) or
    "mot15" (10)."""
    return GT_COLUMNS[n_columns]


def read_gt(path: str | Path, info: SequenceInfo | None = None, clip: bool = True) -> BoxTable:
    """Ground truth (MOT16/17/20 or MOT15 layout, chosen by the column count; see module doc).

    Returns:
        BoxTable: score = consider flag (0/1), cls = class (MOT15: 1), visibility in [0, 1]
        (MOT15: 1). Clipped to the image when ``info`` is given and ``clip`` is true.
    """
    path = Path(path)
    rows = parse_rows(path, read_text(path), GT_COLUMNS)
    if len(rows) == 0:
        return BoxTable.empty()
    frame = _frames(path, rows, info)
    track_id = _ids(path, rows, frame, "ground truth")
    box = _boxes(path, rows, min_size=None)
    consider = rows.values[:, 6]
    first_bad_row(
        path,
        rows.lines,
        (consider != 0) & (consider != 1),
        lambda i: f"column 7 (consider flag) must be 0 or 1, got {consider[i]:g}",
    )
    if gt_format(rows.n_columns) == "mot16":
        cls = check_integer(path, rows, 7, "class")
        visibility = rows.values[:, 8]
        first_bad_row(
            path,
            rows.lines,
            (visibility < 0) | (visibility > 1),
            lambda i: f"visibility must lie in [0, 1], got {visibility[i]:g}",
        )
    else:
        cls = np.full(len(rows), PEDESTRIAN)
        visibility = np.ones(len(rows))
    table = BoxTable(frame, track_id, box, consider, cls, visibility)
    if info is not None and clip:
        table, outside = clip_to_image(table, info.width, info.height)
        warn_outside(path, rows.lines, outside, info)
    return table


def read_detections(
    path: str | Path,
    info: SequenceInfo | None = None,
    score_rule: ScoreRule | None = None,
    clip: bool = True,
    beyond_length: bool = False,
) -> BoxTable:
    """Detections ``frame, -1, left, top, w, h, score, ...`` (7 to 10 columns).

    ``score_rule`` None keeps raw scores and every row; otherwise it is applied after reading
    (and after clipping). track_id = -1, cls = -1, visibility = 1. ``beyond_length`` accepts
    frames past ``info.length`` (a video whose frame count is known only once it is read).
    """
    path = Path(path)
    rows = parse_rows(path, read_text(path), DETECTION_COLUMNS)
    if len(rows) == 0:
        return BoxTable.empty()
    frame = _frames(path, rows, None if beyond_length else info)
    check_integer(path, rows, 1, "id")
    box = _boxes(path, rows, min_size=None)
    n = len(rows)
    table = BoxTable(frame, np.full(n, -1), box, rows.values[:, 6], np.full(n, -1), np.ones(n))
    if info is not None and clip:
        table, outside = clip_to_image(table, info.width, info.height)
        warn_outside(path, rows.lines, outside, info)
    if score_rule is not None:
        table = apply_score_rule(table, score_rule)
    return table


def read_results(path: str | Path, info: SequenceInfo | None = None) -> BoxTable:
    """Tracker results ``frame, id, left, top, w, h, score, ...`` (7 to 10 columns), unclipped.

    cls = -1, visibility = 1. Ids must be >= 0 and unique within a frame.
    """
    path = Path(path)
    rows = parse_rows(path, read_text(path), RESULT_COLUMNS)
    if len(rows) == 0:
        return BoxTable.empty()
    frame = _frames(path, rows, info)
    track_id = _ids(path, rows, frame, "result")
    box = _boxes(path, rows, min_size=0.0)
    n = len(rows)
    return BoxTable(frame, track_id, box, rows.values[:, 6], np.full(n, -1), np.ones(n))


# --------------------------------------------------------------------------- writers


def _rounded(values: np.ndarray, decimals: int) -> np.ndarray:
    # Adding 0.0 turns -0.0 into 0.0, so a tiny negative never prints as "-0.00".
    return np.round(values, decimals) + 0.0


def format_rows(table: BoxTable, order: np.ndarray, layout: Literal["gt", "boxes"]) -> str:
    """MOTChallenge lines for the rows of ``table`` in ``order`` (K,) int.

    ``layout`` "boxes" gives ``frame,id,left,top,w,h,score,-1,-1,-1`` (results, detections),
    "gt" gives ``frame,id,left,top,w,h,consider,class,visibility`` (MOT16 ground truth).
    """
    for name, values in (("box", table.box), ("score", table.score)):
        if not np.isfinite(values).all():
            raise ValueError(f"cannot write a table with non-finite {name} values")
    box, score = f"%.{BOX_DECIMALS}f", f"%.{SCORE_DECIMALS}f"
    columns = [
        table.frame[order],
        table.track_id[order],
        *_rounded(table.xywh[order], BOX_DECIMALS).T,
        _rounded(table.score[order], SCORE_DECIMALS),
    ]
    if layout == "gt":
        columns += [table.cls[order], _rounded(table.visibility[order], SCORE_DECIMALS)]
        line = f"%d,%d,{box},{box},{box},{box},%d,%d,{score}\n"
    else:
        line = f"%d,%d,{box},{box},{box},{box},{score},-1,-1,-1\n"
    return "".join(line % row for row in zip(*columns, strict=True))


def write_results(path: str | Path, table: BoxTable) -> None:
    """Tracker results in MOTChallenge format ``frame,id,left,top,w,h,score,-1,-1,-1``, sorted by
    frame then id, written atomically; equal tables give byte-identical files."""
    order = np.lexsort((table.track_id, table.frame))
    write_text_atomic(path, format_rows(table, order, "boxes"))


def write_gt(path: str | Path, table: BoxTable) -> None:
    """Ground truth in MOT16 layout ``frame,id,left,top,w,h,consider,class,visibility``
    (consider = ``table.score``), sorted by frame then id."""
    order = np.lexsort((table.track_id, table.frame))
    write_text_atomic(path, format_rows(table, order, "gt"))


def write_detections(path: str | Path, table: BoxTable) -> None:
    """Detections ``frame,-1,left,top,w,h,score,-1,-1,-1``, sorted by frame (stable)."""
    order = np.argsort(table.frame, kind="stable")
    table = replace(table, track_id=np.full(len(table), -1), _frame_index=None)
    write_text_atomic(path, format_rows(table, order, "boxes"))


# --------------------------------------------------------------------------- sequences


def find_sequences(path: str | Path) -> list[Path]:
    """Sequence folders (those holding ``seqinfo.ini``) at or under ``path``, sorted.

    ``path`` may be a sequence folder, its ``seqinfo.ini`` or any dataset root.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(path, "no such file or folder")
    if path.is_file():
        if path.name != "seqinfo.ini":
            raise InputError(path, "expected a sequence folder, a seqinfo.ini or a dataset root")
        return [path.parent]
    if (path / "seqinfo.ini").is_file():
        return [path]
    found = sorted(p.parent for p in path.rglob("seqinfo.ini") if p.is_file())
    if not found:
        raise InputError(path, "no MOTChallenge sequence (no seqinfo.ini) in this folder")
    return found


def load_sequence(
    folder: str | Path,
    with_gt: bool = True,
    with_det: bool = True,
    score_rule: ScoreRule | Literal["auto"] | Callable[[np.ndarray], ScoreRule] | None = "auto",
    image_dir: str | Path | None = None,
) -> Sequence:
    """A MOTChallenge sequence folder: ``seqinfo.ini``, ``img1/``, ``gt/gt.txt``, ``det/det.txt``.

    Args:
        with_gt, with_det: read ``gt/gt.txt`` / ``det/det.txt``; the file must then exist.
        score_rule: for detections: "auto" (:func:`auto_score_rule` on the raw scores read),
            a ScoreRule, a function of the raw scores giving one, or None for raw scores
            (:func:`polycepta.io.scores.resolve_score_rule`).
        image_dir: use this image folder instead of the one seqinfo.ini names (e.g. the MOT16-09
            frames for MOT15 ADL-Rundle-6). Without it, a missing image folder gives
            ``info.image_dir = None``: annotations still load, frames cannot be read.
    Boxes are clipped to the image; rows outside ``1..seqLength`` are errors.
    """
    folder = Path(folder)
    if folder.is_file() and folder.name == "seqinfo.ini":
        folder = folder.parent
    info = read_seqinfo(folder / "seqinfo.ini")
    if image_dir is not None:
        image_dir = Path(image_dir)
        if not image_dir.is_dir():
            raise InputError(image_dir, "image folder not found")
        info = replace(info, image_dir=image_dir)
    elif info.image_dir is not None and not info.image_dir.is_dir():
        info = replace(info, image_dir=None)
    gt = read_gt(folder / "gt" / "gt.txt", info) if with_gt else None
    det, described = None, ""
    if with_det:
        det = read_detections(folder / "det" / "det.txt", info)
        rule = resolve_score_rule(score_rule, det.score)
        if rule is not None:
            det = apply_score_rule(det, rule)
            described = rule.describe()
    return Sequence(
        info=info, root=folder, gt=gt, det=det, source_format="mot", score_rule=described
    )
