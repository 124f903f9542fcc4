"""Whole-sequence ghost-track removal: a track is kept only if the evidence of its whole life
reaches ``Tracker3DConfig.min_track_evidence`` (RobMOT removes such "ghost" tracks after the
sequence the same way; this evidence is ours: matched frames, weighted by score, less the
frames it lost), its boxes are not longer than a car (``max_track_length``) and, with 2D
detections fused, the camera confirmed enough of its 3D matches
(``fusion2d.min_confirmed_fraction``).

Frame-by-frame confirmation (``min_hits``) has to decide on a track's first frames, so it
either reports the first frames of short false tracks or drops the first frames of true ones;
after the sequence a false track shows as what it is: short, weakly scored, often lost, or
never seen by the camera (docs/kitti3d.md, "The false positives under Kitti2DBox").
"""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np

from polycepta.tracking3d.boxes import L
from polycepta.tracking3d.config3d import Tracker3DConfig
from polycepta.tracking3d.frame3d import Output3D


class SequenceRows:
    """Every output row of a sequence, frame after frame, each part concatenated when a
    rule first asks for it: (n,) arrays. index: each row's track among ``tracks`` (the
    sorted track ids, (u,)); matched: a 3D detection matched it; kept_2d: it carries a 2D
    box; known: 2D detections were fused in its frame; confirmed: a 2D detection confirmed
    its 3D detection."""

    def __init__(self, outputs: list[Output3D]):
        self.outputs = outputs
        self.counts = [len(o.track_id) for o in outputs]
        self.tracks, self.index = np.unique(self._cat(lambda o: o.track_id), return_inverse=True)

    def _cat(self, part) -> np.ndarray:
        """One (n,) array of ``part(output)`` over every frame."""
        parts = [part(o) for o in self.outputs]
        return np.concatenate(parts) if parts else np.zeros(0)

    @cached_property
    def matched(self) -> np.ndarray:
        return self._cat(lambda o: o.det_index) >= 0

    @cached_property
    def score(self) -> np.ndarray:
        return self._cat(lambda o: o.score)

    @cached_property
    def frame(self) -> np.ndarray:
        return np.repeat(np.arange(len(self.outputs)), self.counts)

    @cached_property
    def length(self) -> np.ndarray:
        return self._cat(lambda o: o.boxes[:, L])

    @cached_property
    def kept_2d(self) -> np.ndarray:
        return ~np.isnan(self._cat(lambda o: o.box2d[:, 0]))

    @cached_property
    def known(self) -> np.ndarray:
        return self._cat(lambda o: np.full(len(o.track_id), o.confirmed is not None))

    @cached_property
    def confirmed(self) -> np.ndarray:
        def flags(o: Output3D) -> np.ndarray:
            return np.zeros(len(o.track_id), bool) if o.confirmed is None else o.confirmed

        return self._cat(flags).astype(bool)


def _evidence(rows: SequenceRows, config: Tracker3DConfig) -> np.ndarray:
    """(u,) evidence per track (see :func:`track_evidence`)."""
    u = len(rows.tracks)
    gain = 1.0 + config.evidence_per_logit * np.maximum(rows.score - config.high_score, 0.0)
    total = np.bincount(rows.index, weights=np.where(rows.matched, gain, 0.0), minlength=u)
    if config.evidence_per_missed_frame <= 0 or not u:
        return total
    first, last = np.full(u, rows.frame.size), np.full(u, -1)
    np.minimum.at(first, rows.index[rows.matched], rows.frame[rows.matched])
    np.maximum.at(last, rows.index[rows.matched], rows.frame[rows.matched])
    span = (rows.frame >= first[rows.index]) & (rows.frame <= last[rows.index])
    seen = np.bincount(rows.index[span & (rows.matched | rows.kept_2d)], minlength=u)
    missed = np.maximum(last - first + 1 - seen, 0)
    return total - config.evidence_per_missed_frame * missed


def _share(rows: SequenceRows) -> tuple[np.ndarray, np.ndarray]:
    """(u,) camera-confirmed share of each track's 3D matches in frames with 2D detections,
    and (u,) whether it has any such match."""
    u = len(rows.tracks)
    asked = rows.matched & rows.known
    count = np.bincount(rows.index[asked], minlength=u)
    hits = np.bincount(rows.index[asked & rows.confirmed], minlength=u)
    return hits / np.maximum(count, 1), count > 0


def _as_dict(rows: SequenceRows, values: np.ndarray, present: np.ndarray) -> dict[int, float]:
    return dict(zip(rows.tracks[present].tolist(), values[present].tolist(), strict=True))


def track_evidence(outputs: list[Output3D], config: Tracker3DConfig) -> dict[int, float]:
    """Track id -> its evidence over ``outputs`` (one per frame; tracks never 3D-matched are
    absent): every frame a 3D detection matched it (``det_index >= 0``) adds ``1 +
    evidence_per_logit * max(score - high_score, 0)``; frames kept by a 2D box or coasting add
    nothing. Every frame between its first and last 3D match in which neither a 3D detection
    matched it nor a 2D box kept it takes ``evidence_per_missed_frame`` off: a track that the
    detector keeps losing is more likely a false one (RobMOT's validation score likewise falls
    with the gap before each match)."""
    rows = SequenceRows(outputs)
    matched = np.bincount(rows.index[rows.matched], minlength=len(rows.tracks)) > 0
    return _as_dict(rows, _evidence(rows, config), matched)


def confirmed_fraction(outputs: list[Output3D]) -> dict[int, float]:
    """Track id -> the fraction of its 3D-matched frames in which a 2D detection confirmed
    the matched 3D detection, over the frames that had 2D detections fused (tracks never
    3D-matched in such a frame are absent)."""
    rows = SequenceRows(outputs)
    share, present = _share(rows)
    return _as_dict(rows, share, present)


def mean_length(outputs: list[Output3D]) -> dict[int, float]:
    """Track id -> the mean length (metres, box column ``l``) of its reported boxes."""
    rows = SequenceRows(outputs)
    count = np.bincount(rows.index, minlength=len(rows.tracks))
    mean = np.bincount(rows.index, weights=rows.length, minlength=len(rows.tracks)) / count
    return _as_dict(rows, mean, count > 0)


def remove_ghosts(outputs: list[Output3D], config: Tracker3DConfig) -> list[Output3D]:
    """``outputs`` without the rows of tracks whose evidence stays below
    ``min_track_evidence``, whose boxes are longer than ``max_track_length`` on average (a
    truck, bus or trailer, which KITTI does not count as a car), or, with 2D detections
    fused, whose camera-confirmed share of 3D-matched frames stays below
    ``fusion2d.min_confirmed_fraction`` (a track the camera detector hardly ever sees is most
    often a LiDAR ghost or no car). All rows are kept when none of the three is set."""
    share_min, longest = config.fusion2d.min_confirmed_fraction, config.max_track_length
    if config.min_track_evidence <= 0 and share_min <= 0 and longest == math.inf:
        return outputs
    rows = SequenceRows(outputs)
    u = len(rows.tracks)
    good = _evidence(rows, config) >= config.min_track_evidence
    good &= np.bincount(rows.index[rows.matched], minlength=u) > 0
    if share_min > 0:
        share, present = _share(rows)
        good &= ~present | (share >= share_min)
    if longest < math.inf:
        count = np.maximum(np.bincount(rows.index, minlength=u), 1)
        good &= np.bincount(rows.index, weights=rows.length, minlength=u) / count <= longest
    keep = good[rows.index]
    losing = np.zeros(len(outputs), bool)  # frames that lose a row (the others stay as they are)
    losing[rows.frame[~keep]] = True
    ends = np.cumsum(rows.counts).tolist()
    return [
        _rows_of(o, keep[end - len(o.track_id) : end]) if lose else o
        for o, end, lose in zip(outputs, ends, losing.tolist(), strict=True)
    ]


def _rows_of(o: Output3D, m: np.ndarray) -> Output3D:
    """The rows ``m`` (k,) bool of one frame's output (a frame losing none is kept as is)."""
    confirmed = None if o.confirmed is None else o.confirmed[m]
    return Output3D(o.track_id[m], o.boxes[m], o.score[m], o.det_index[m], o.box2d[m], confirmed)
