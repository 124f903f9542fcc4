"""Per-object, temporally ordered appearance sequences built from ground truth and the
embedding cache (paper: Dataset Structure and Training Pipeline).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from polycepta.embedding.tables import EmbeddingTable

PEDESTRIAN = 1  # MOTChallenge class id


@dataclass(frozen=True)
class ObjectFilter:
    """Which ground-truth boxes make training appearances.

    classes: MOTChallenge classes kept (pedestrians by default); None keeps every class.
    min_visibility: boxes more occluded than this are skipped (their crop mostly shows
        another object, a false "next appearance").
    consider_only: drop rows the ground truth marks as not to be considered (flag 0).
    min_length: objects with fewer appearances cannot give a (X_t, X_{t+1}) pair worth it.
    """

    classes: tuple[int, ...] | None = (PEDESTRIAN,)
    min_visibility: float = 0.25
    consider_only: bool = True
    min_length: int = 2


@dataclass
class ObjectSequence:
    """One object's appearances in frame order.

    frames: (L,) int64, increasing (gaps where the object was filtered out or not visible).
    embeddings: (L, d_f) float32.
    boxes: (L, 4) float64 x1, y1, x2, y2 of each appearance, or None when unknown; training
        the backbone end to end crops them again.
    """

    scene: str
    track_id: int
    frames: np.ndarray
    embeddings: np.ndarray
    boxes: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.frames)


def flat_offsets(objects: list[ObjectSequence]) -> np.ndarray:
    """Where each object's appearances start in the flat order of all of them (object 0's
    first), (O + 1,) int64; the last entry is the total number of appearances."""
    return np.r_[0, np.cumsum([len(o) for o in objects], dtype=np.int64)].astype(np.int64)


def half_split(length: int) -> tuple[tuple[int, int], tuple[int, int]]:
    """The common "half-val" protocol: frames 1..L//2 train, L//2+1..L validation (inclusive)."""
    middle = length // 2
    return (1, middle), (middle + 1, length)


def object_sequences(
    scene: str,
    table: EmbeddingTable,
    gt_cls: np.ndarray,
    gt_consider: np.ndarray,
    object_filter: ObjectFilter = ObjectFilter(),
    frame_range: tuple[int, int] | None = None,
) -> list[ObjectSequence]:
    """Split a sequence's cached gt embeddings into per-object sequences.

    Args:
        table: the gt embedding table of one sequence (N rows).
        gt_cls, gt_consider: (N,) class and consider flag of the same rows.
        frame_range: inclusive (first, last) frames kept, e.g. one half of ``half_split``.
    """
    keep = table.valid & (table.visibility >= object_filter.min_visibility)
    if object_filter.classes is not None:
        keep &= np.isin(gt_cls, object_filter.classes)
    if object_filter.consider_only:
        keep &= gt_consider > 0
    if frame_range is not None:
        keep &= (table.frame >= frame_range[0]) & (table.frame <= frame_range[1])
    index = np.flatnonzero(keep)
    order = index[np.lexsort((table.frame[index], table.track_id[index]))]
    ids = table.track_id[order]
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    ends = np.r_[starts[1:], len(order)]
    out = []
    for s, e in zip(starts, ends, strict=True):
        if e - s < object_filter.min_length:
            continue
        rows = order[s:e]
        out.append(
            ObjectSequence(
                scene=scene,
                track_id=int(ids[s]),
                frames=table.frame[rows].copy(),
                embeddings=table.embedding[rows].astype(np.float32),
                boxes=table.box[rows].astype(np.float64),
            )
        )
    return out


def detections_as_objects(
    gt: EmbeddingTable, det: EmbeddingTable, gt_keep: np.ndarray, min_iou: float = 0.5
) -> tuple[EmbeddingTable, np.ndarray]:
    """The detections that cover a ground-truth object, labelled with its identity: what the
    tracker's appearance cue sees (detector boxes, not annotated ones).

    Per frame, detections and the kept ground-truth rows (``gt_keep`` (N_gt,) bool) are
    matched one to one by IoU (Hungarian, IoU >= ``min_iou``). Returns the matched detections
    as a table with the ground truth's track ids and visibilities, (M rows), and the index of
    each one's ground-truth row, (M,) int64 (to carry class and consider flags).
    """
    from scipy.optimize import linear_sum_assignment

    from polycepta.boxes import iou_matrix

    det_rows, gt_rows = [], []
    usable = det.valid
    for frame in np.intersect1d(np.unique(gt.frame[gt_keep]), np.unique(det.frame[usable])):
        g = np.flatnonzero(gt_keep & (gt.frame == frame))
        d = np.flatnonzero(usable & (det.frame == frame))
        iou = iou_matrix(gt.box[g], det.box[d])  # (g, d)
        rows, cols = linear_sum_assignment(-iou)
        ok = iou[rows, cols] >= min_iou
        gt_rows.append(g[rows[ok]])
        det_rows.append(d[cols[ok]])
    d_idx = np.concatenate(det_rows) if det_rows else np.zeros(0, np.int64)
    g_idx = np.concatenate(gt_rows) if gt_rows else np.zeros(0, np.int64)
    table = EmbeddingTable(
        frame=det.frame[d_idx],
        track_id=gt.track_id[g_idx],
        box=det.box[d_idx],
        visibility=gt.visibility[g_idx],
        embedding=det.embedding[d_idx],
        valid=det.valid[d_idx],
    )
    return table, g_idx.astype(np.int64)
