"""What the tracker knows about a matched crop besides its pixels: the observation's context.

An appearance cue that is told only the embedding cannot tell a clean crop from one half
covered by a passer-by, cut from a badly placed box or matched against motion's advice. The
tracker knows all of that; :func:`observation_context` gathers it, vectorised over the k
observations of a frame, and the cue's update may read it (Deep OC-SORT's score-adaptive
average reads the score; the context gate of :mod:`polycepta.appearance.model` reads every
field through :func:`gate_features`). Shapes: n detections of the frame, k observations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from polycepta.boxes import iou_matrix

# Features of the context gate, in the column order of :func:`gate_features`; every one is 0
# for a clean observation (confident, uncovered, as tall and as wide as the track, where
# motion expected it, one frame after the last update), so a gate whose context weights are 0
# is the gate of the agreement alone.
GATE_FEATURES = (
    "1 - score",
    "coverage",
    "in_front",
    "|log height_ratio|",
    "|log aspect_ratio|",
    "1 - motion_iou",
    "log1p(seconds_since_update)",
)
# Seconds beyond which an appearance counts as equally old (a track no crop has taught yet
# has no last update at all).
MAX_SECONDS = 60.0


@dataclass(frozen=True)
class ObservationContext:
    """The context of k observations (a detection's crop given to a track), (k,) float64 each.

    score: the detection's score. trust: Deep OC-SORT's (score - t) / (1 - t) in [0, 1], t the
    score above which detections are embedded. coverage: the largest fraction of the box that
    another detection of the frame covers. in_front: the same for the detections standing in
    front of it (a lower bottom edge, nearer the camera). height_ratio, aspect_ratio: the
    box's height and width / height over the track's predicted box's. motion_iou: IoU of the
    box with the track's predicted box (how much motion agrees with the match).
    seconds_since_update: since a crop last taught the track (capped at MAX_SECONDS).
    """

    score: np.ndarray
    trust: np.ndarray
    coverage: np.ndarray
    in_front: np.ndarray
    height_ratio: np.ndarray
    aspect_ratio: np.ndarray
    motion_iou: np.ndarray
    seconds_since_update: np.ndarray

    def __len__(self) -> int:
        return len(self.score)

    def subset(self, keep: np.ndarray) -> ObservationContext:
        """The observations selected by ``keep`` ((k,) bool or indices)."""
        return ObservationContext(**{k: v[keep] for k, v in self.__dict__.items()})

    def as_dict(self) -> dict[str, np.ndarray]:
        return dict(self.__dict__)


def coverage_by_others(boxes: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For the detections ``rows`` (k,) of a frame's ``boxes`` (n, 4): the largest fraction of
    each one's area another box covers, and the same over the boxes in front of it (bottom
    edge lower in the image): two (k,) arrays in [0, 1]."""
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    own = boxes[rows]  # (k, 4)
    if len(own) == 0:
        return np.zeros(0), np.zeros(0)
    wh = np.clip(
        np.minimum(own[:, None, 2:], boxes[None, :, 2:])
        - np.maximum(own[:, None, :2], boxes[None, :, :2]),
        0.0,
        None,
    )  # (k, n, 2)
    area = np.maximum((own[:, 2] - own[:, 0]) * (own[:, 3] - own[:, 1]), 1e-9)
    covered = wh[..., 0] * wh[..., 1] / area[:, None]  # (k, n)
    covered[np.arange(len(rows)), rows] = 0.0  # not by itself
    front = boxes[None, :, 3] > own[:, None, 3]
    return covered.max(axis=1), np.where(front, covered, 0.0).max(axis=1)


def observation_context(
    boxes: np.ndarray,
    scores: np.ndarray,
    rows: np.ndarray,
    track_boxes: np.ndarray,
    seconds: np.ndarray,
    embed_thresh: float,
) -> ObservationContext:
    """The context of k observations.

    Args:
        boxes, scores: the frame's detections, (n, 4) x1, y1, x2, y2 and (n,).
        rows: (k,) the observed detections (indices into ``boxes``).
        track_boxes: (k, 4) each observing track's predicted box (a new track: its box).
        seconds: (k,) since a crop last taught each track.
        embed_thresh: the score above which detections are embedded (trust's zero).
    """
    rows = np.asarray(rows, np.int64).reshape(-1)
    own = np.asarray(boxes, np.float64).reshape(-1, 4)[rows]
    track = np.asarray(track_boxes, np.float64).reshape(-1, 4)
    score = np.asarray(scores, np.float64).reshape(-1)[rows]
    coverage, in_front = coverage_by_others(boxes, rows)
    size, track_size = own[:, 2:] - own[:, :2], track[:, 2:] - track[:, :2]
    height_ratio = size[:, 1] / np.maximum(track_size[:, 1], 1e-9)
    aspect = size[:, 0] / np.maximum(size[:, 1], 1e-9)
    aspect_ratio = aspect / np.maximum(track_size[:, 0] / np.maximum(track_size[:, 1], 1e-9), 1e-9)
    motion_iou = np.diagonal(iou_matrix(own, track)).copy() if len(rows) else np.zeros(0)
    span = max(1.0 - embed_thresh, 1e-9)
    return ObservationContext(
        score=score,
        trust=np.clip((score - embed_thresh) / span, 0.0, 1.0),
        coverage=coverage,
        in_front=in_front,
        height_ratio=height_ratio,
        aspect_ratio=aspect_ratio,
        motion_iou=motion_iou,
        seconds_since_update=np.clip(np.asarray(seconds, np.float64).reshape(-1), 0, MAX_SECONDS),
    )


def gate_features(context: ObservationContext | None, k: int) -> np.ndarray:
    """The context gate's inputs, (k, len(GATE_FEATURES)) float32 (:data:`GATE_FEATURES`);
    no context: zeros (a clean observation)."""
    if context is None:
        return np.zeros((k, len(GATE_FEATURES)), np.float32)
    ratio = np.maximum
    return np.stack(
        [
            1.0 - np.clip(context.score, 0.0, 1.0),
            context.coverage,
            context.in_front,
            np.abs(np.log(ratio(context.height_ratio, 1e-6))),
            np.abs(np.log(ratio(context.aspect_ratio, 1e-6))),
            1.0 - context.motion_iou,
            np.log1p(context.seconds_since_update),
        ],
        axis=1,
    ).astype(np.float32)
