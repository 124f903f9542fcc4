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
    0)``; frames kept by a 2D box or coasting add nothing."""
    ids = np.concatenate([o.track_id[o.det_index >= 0] for o in outputs] or [np.zeros(0, int)])
    scores = np.concatenate([o.score[o.det_index >= 0] for o in outputs] or [np.zeros(0)])
    gain = 1.0 + config.evidence_per_logit * np.maximum(scores - config.high_score, 0.0)
    unique, index = np.unique(ids, return_inverse=True)
    total = np.bincount(index, weights=gain, minlength=len(unique))
    return dict(zip(unique.tolist(), total.tolist(), strict=True))


def remove_ghosts(outputs: list[Output3D], config: Tracker3DConfig) -> list[Output3D]:
    """``outputs`` without the rows of tracks whose evidence stays below
    ``min_track_evidence`` (all of them kept when it is 0)."""
    if config.min_track_evidence <= 0:
        return outputs
    evidence = track_evidence(outputs, config)
    kept = np.array([i for i, e in evidence.items() if e >= config.min_track_evidence], np.int64)
    # one membership test over every frame's rows, then split back into frames
    keep = np.isin(np.concatenate([o.track_id for o in outputs] or [np.zeros(0, np.int64)]), kept)
    masks = np.split(keep, np.cumsum([len(o.track_id) for o in outputs])[:-1])
    return [
        Output3D(o.track_id[m], o.boxes[m], o.score[m], o.det_index[m], o.box2d[m])
        for o, m in zip(outputs, masks, strict=True)
    ]
