"""The tracker's frame boundary as typed values: one frame's detections in, its tracks and
the matches behind them (:class:`Association`, for diagnostics) out.

:meth:`polycepta.tracking.tracker.Tracker.step` takes a :class:`FrameDetections` and returns
:class:`FrameTracks`; :meth:`~polycepta.tracking.tracker.Tracker.update` is the same on rows
(``(n, 5|6)`` in, ``(k, 7|8)`` out), for callers that hold arrays. Shapes: n detections, k
tracks matched in the frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from polycepta.structures import PolyceptaError

# Stages of association, as recorded in Association.stage.
STAGE_HIGH, STAGE_LOW, STAGE_UNCONFIRMED = 1, 2, 3


@dataclass(frozen=True)
class FrameDetections:
    """One frame's detections.

    boxes: (n, 4) float64 x1, y1, x2, y2 in pixels; scores: (n,) float64 confidences in
    [0, 1] (NaN allowed: such rows are ignored); classes: (n,) int64, or None when the detector
    gives none. Rows with a non-positive width or height or a non-finite box are ignored by the
    tracker.
    """

    boxes: np.ndarray
    scores: np.ndarray
    classes: np.ndarray | None = None

    def __post_init__(self) -> None:
        boxes = np.asarray(self.boxes, dtype=np.float64).reshape(-1, 4)
        scores = np.asarray(self.scores, dtype=np.float64).reshape(len(boxes))
        object.__setattr__(self, "boxes", boxes)
        object.__setattr__(self, "scores", scores)
        if self.classes is not None:
            classes = np.asarray(self.classes).astype(np.int64).reshape(len(boxes))
            object.__setattr__(self, "classes", classes)
        finite = scores[np.isfinite(scores)]
        if ((finite < 0.0) | (finite > 1.0)).any():
            raise PolyceptaError(
                f"detection scores must lie in [0, 1] (got {finite.min():g}..{finite.max():g}): "
                "map raw detector scores first, e.g. with polycepta.io.apply_score_rule(table, "
                "auto_score_rule(...)) as the CLI does, or load the sequence with "
                "polycepta.io.load_sequence"
            )

    def __len__(self) -> int:
        return len(self.boxes)

    @classmethod
    def from_rows(cls, rows) -> FrameDetections:
        """From (n, 5) ``x1, y1, x2, y2, score`` or (n, 6) rows with a class column."""
        rows = np.asarray(rows, dtype=np.float64)
        if rows.size == 0:
            rows = rows.reshape(0, rows.shape[1] if rows.ndim == 2 else 5)
        if rows.ndim != 2 or rows.shape[1] not in (5, 6):
            raise ValueError(f"detections must be (n, 5) or (n, 6), got shape {rows.shape}")
        classes = rows[:, 5] if rows.shape[1] == 6 else None
        return cls(rows[:, :4], rows[:, 4], classes)

    def class_or_unknown(self) -> np.ndarray:
        """(n,) int64 classes, -1 where the detector gives none."""
        return np.full(len(self), -1, np.int64) if self.classes is None else self.classes


@dataclass(frozen=True)
class FrameTracks:
    """The confirmed tracks matched in one frame, sorted by track id.

    boxes: (k, 4) float64 x1, y1, x2, y2 (Kalman-updated or the detection's, see
    ``TrackerConfig.output_box``); track_id: (k,) int64; score: (k,) float64, the matched
    detection's; classes: (k,) int64, or None when the detections had none; det_index: (k,)
    int64, the matched detection's row in the frame's detections.
    """

    boxes: np.ndarray
    track_id: np.ndarray
    score: np.ndarray
    classes: np.ndarray | None
    det_index: np.ndarray

    def __len__(self) -> int:
        return len(self.track_id)

    def rows(self) -> np.ndarray:
        """(k, 7) ``x1, y1, x2, y2, track_id, score, det_index``, or (k, 8) with the class
        before det_index, float64 (what :meth:`Tracker.update` returns)."""
        cols = [self.boxes, self.track_id[:, None], self.score[:, None]]
        if self.classes is not None:
            cols.append(self.classes[:, None])
        cols.append(self.det_index[:, None])
        return np.concatenate(cols, axis=1).astype(np.float64)


@dataclass
class Association:
    """The matches made by one :meth:`Tracker.update` call (k rows, one per match).

    Attributes:
        track_id: (k,) int64.
        det_index: (k,) int64, row of the matched detection in that call's input.
        stage: (k,) int64, 1 high-score fused, 2 low-score IoU, 3 unconfirmed IoU.
        motion_cost: (k,) the trajectory cost C_k of the pair (1 - IoU, times score with
            ``fuse_score`` in stages 1 and 3).
        appearance_sim: (k,) cosine similarity M_p, NaN where the appearance cue was unavailable.
        fused_cost: (k,) the cost the assignment used.
        appearance_updated: (k,) bool, the track's appearance was updated with this detection.
    """

    track_id: np.ndarray
    det_index: np.ndarray
    stage: np.ndarray
    motion_cost: np.ndarray
    appearance_sim: np.ndarray
    fused_cost: np.ndarray
    appearance_updated: np.ndarray

    @classmethod
    def empty(cls) -> Association:
        i, f = np.zeros(0, np.int64), np.zeros(0)
        return cls(i, i, i, f, f, f, np.zeros(0, dtype=bool))


def stage_records(stage, track_ids, det_idx, matches, motion, sim, fused, updated):
    """Association columns of one stage's k matches; matches (k, 2) index its matrices."""
    r, c = matches[:, 0], matches[:, 1]
    return (
        track_ids,
        det_idx,
        np.full(len(r), stage, np.int64),
        motion[r, c],
        np.full(len(r), np.nan) if sim is None else sim[r, c],
        fused[r, c],
        updated,
    )


@dataclass(frozen=True)
class FrameContext:
    """What every association stage of one frame reads: the frame number, the tracks'
    predicted boxes (m, 4) and their IoU with the high-score detections (m, h), the
    detections' boxes (n, 4), scores (n,) and classes (n,), the
    high-score detections (h,) and their embeddings (h, d) and validity (h,)."""

    now: int
    track_boxes: np.ndarray
    iou_high: np.ndarray
    boxes: np.ndarray
    scores: np.ndarray
    cls: np.ndarray
    high: np.ndarray
    det_emb: np.ndarray
    det_valid: np.ndarray
