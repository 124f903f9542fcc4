"""Per-object, temporally ordered appearance sequences built from ground truth and the
embedding cache (paper: Dataset Structure and Training Pipeline).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from polycepta.embedding.cache import EmbeddingTable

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
