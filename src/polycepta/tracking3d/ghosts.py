"""Whole-sequence ghost-track removal: a track is kept only if the evidence of its whole life
reaches ``Tracker3DConfig.min_track_evidence`` (RobMOT removes such "ghost" tracks after the
sequence the same way; this evidence is ours: matched frames, weighted by score).

Frame-by-frame confirmation (``min_hits``) has to decide on a track's first frames, so it
either reports the first frames of short false tracks or drops the first frames of true ones;
after the sequence a false track shows as what it is: short and weakly scored.
"""

from __future__ import annotations

import numpy as np

from polycepta.tracking3d.config3d import Tracker3DConfig
from polycepta.tracking3d.tracker3d import Output3D


def track_evidence(outputs: list[Output3D], config: Tracker3DConfig) -> dict[int, float]:
    """Track id -> its evidence over ``outputs`` (one per frame): every frame a 3D detection
    matched it (``det_index >= 0``) adds ``1 + evidence_per_logit * max(score - high_score,
    0)``; frames kept by a 2D box or coasting add nothing. Every frame between its first and
    last 3D match in which neither a 3D detection matched it nor a 2D box kept it takes
    ``evidence_per_missed_frame`` off: a track that the detector keeps losing is more likely
    a false one (RobMOT's validation score likewise falls with the gap before each match)."""
    empty_ids, empty = np.zeros(0, np.int64), np.zeros(0)
    ids = np.concatenate([o.track_id for o in outputs] or [empty_ids])
    matched = np.concatenate([o.det_index >= 0 for o in outputs] or [empty_ids]).astype(bool)
    scores = np.concatenate([o.score for o in outputs] or [empty])[matched]
    gain = 1.0 + config.evidence_per_logit * np.maximum(scores - config.high_score, 0.0)
    unique, index = np.unique(ids[matched], return_inverse=True)
    total = np.bincount(index, weights=gain, minlength=len(unique))
    if config.evidence_per_missed_frame > 0 and len(unique):
        total -= config.evidence_per_missed_frame * _missed_frames(outputs, ids, matched, unique)
    return dict(zip(unique.tolist(), total.tolist(), strict=True))


def _missed_frames(outputs, ids, matched, unique) -> np.ndarray:
    """(u,) frames between each track's first and last 3D match (``unique``, sorted ids) in
    which it was neither matched in 3D nor kept by a 2D box. ids / matched: (n,) over every
    output row of every frame."""
    frame = np.repeat(np.arange(len(outputs)), [len(o.track_id) for o in outputs])
    kept_2d = np.concatenate([~np.isnan(o.box2d[:, 0]) for o in outputs])
    where = np.searchsorted(unique, ids[matched])
    first = np.full(len(unique), len(outputs))
    last = np.full(len(unique), -1)
    np.minimum.at(first, where, frame[matched])
    np.maximum.at(last, where, frame[matched])
    seen = matched | kept_2d
    slot = np.minimum(np.searchsorted(unique, ids[seen]), len(unique) - 1)
    inside = (
        (unique[slot] == ids[seen]) & (frame[seen] >= first[slot]) & (frame[seen] <= last[slot])
    )
    return last - first + 1 - np.bincount(slot[inside], minlength=len(unique))


def confirmed_fraction(outputs: list[Output3D]) -> dict[int, float]:
    """Track id -> the fraction of its 3D-matched frames in which a 2D detection confirmed
    the matched 3D detection, over the frames that had 2D detections fused (tracks never
    3D-matched in such a frame are absent)."""
    rows = [o for o in outputs if o.confirmed is not None]
    ids = np.concatenate([o.track_id[o.det_index >= 0] for o in rows] or [np.zeros(0, int)])
    flags = np.concatenate([o.confirmed[o.det_index >= 0] for o in rows] or [np.zeros(0)])
    unique, index = np.unique(ids, return_inverse=True)
    share = np.bincount(index, weights=flags, minlength=len(unique)) / np.bincount(index)
    return dict(zip(unique.tolist(), share.tolist(), strict=True))


def remove_ghosts(outputs: list[Output3D], config: Tracker3DConfig) -> list[Output3D]:
    """``outputs`` without the rows of tracks whose evidence stays below
    ``min_track_evidence`` or, with 2D detections fused, whose camera-confirmed share of
    3D-matched frames stays below ``fusion2d.min_confirmed_fraction`` (a track the camera
    detector hardly ever sees is most often a LiDAR ghost or no car: docs/kitti3d.md). All
    rows are kept when both are 0."""
    share_min = config.fusion2d.min_confirmed_fraction
    if config.min_track_evidence <= 0 and share_min <= 0:
        return outputs
    evidence = track_evidence(outputs, config)
    good = {i for i, e in evidence.items() if e >= config.min_track_evidence}
    if share_min > 0:
        share = confirmed_fraction(outputs)
        good -= {i for i, f in share.items() if f < share_min}
    kept = np.array(sorted(good), np.int64)
    # one membership test over every frame's rows, then split back into frames
    keep = np.isin(np.concatenate([o.track_id for o in outputs] or [np.zeros(0, np.int64)]), kept)
    masks = np.split(keep, np.cumsum([len(o.track_id) for o in outputs])[:-1])
    return [
        Output3D(
            o.track_id[m],
            o.boxes[m],
            o.score[m],
            o.det_index[m],
            o.box2d[m],
            None if o.confirmed is None else o.confirmed[m],
        )
        for o, m in zip(outputs, masks, strict=True)
    ]
