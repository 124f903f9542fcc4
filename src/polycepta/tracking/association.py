"""The tracker's association stages as functions of its track arrays (ByteTrack's order).

Stage 1 (:func:`match_confirmed`): confirmed tracks against the high-score detections with the
fused cost of :mod:`polycepta.tracking.fusion`; stages 2 and 3 (:func:`match_iou`): the
remaining tracked tracks against low-score detections and tentative tracks against the
remaining high ones, on IoU alone. Each returns the matched track rows, the matched detection
positions, what is left on both sides, and the stage's
:class:`~polycepta.tracking.frame.Association` columns. They read the
:class:`~polycepta.tracking.tracker.Tracker`'s arrays and change nothing.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from polycepta.boxes import iou_matrix
from polycepta.tracking.assignment import linear_assignment
from polycepta.tracking.cost import FORBIDDEN, motion_cost, motion_cost_from_iou
from polycepta.tracking.frame import STAGE_HIGH, FrameContext, stage_records
from polycepta.tracking.fusion import PairEvidence, fused_cost, pair_mask
from polycepta.tracking.lifecycle import LOST, TENTATIVE

if TYPE_CHECKING:
    from polycepta.tracking.tracker import Tracker


def class_mask(tracker: Tracker, cost: np.ndarray, track_idx: np.ndarray, det_idx: np.ndarray, cls):
    if tracker.config.per_class and cost.size:
        cost[tracker._cls[track_idx, None] != cls[None, det_idx]] = FORBIDDEN
    return cost


def score_weights(tracker: Tracker, scores: np.ndarray) -> np.ndarray | None:
    return scores if tracker.config.fuse_score else None


def match_confirmed(tracker: Tracker, ctx: FrameContext):
    """Stage 1: confirmed tracks vs high-score detections, fused cost; tracked and lost
    tracks together, or with ``cascade_seconds`` the tracks lost for longer than that
    matched only to the detections the others left (DeepSORT's matching cascade in two
    steps: a track whose prediction has drifted for long cannot take a detection its
    followed neighbour explains); then, with ``recover_iou``, :func:`recover`.

    Returns track rows (k,), positions in ``high`` (k,), unmatched track rows,
    unmatched positions in ``high``, and the stage's Association columns.
    """
    everything = np.arange(len(ctx.high))
    confirmed = tracker._state != TENTATIVE
    if tracker.config.cascade_seconds is None:
        steps = [np.flatnonzero(confirmed)]
    else:
        lost_for = (ctx.now - tracker._last) / tracker.frame_rate
        late = confirmed & (tracker._state == LOST) & (lost_for > tracker.config.cascade_seconds)
        steps = [np.flatnonzero(confirmed & ~late), np.flatnonzero(late)]
    left, results, unmatched = everything, [], []
    for pool in steps:
        tracks, pos, missed, left, record = match_fused(tracker, ctx, pool, left)
        results.append((tracks, pos, record))
        unmatched.append(missed)
    unmatched = np.concatenate(unmatched)
    if tracker.config.recover_iou is not None:
        tracks, pos, unmatched, left, record = recover(tracker, ctx, unmatched, left)
        results.append((tracks, pos, record))
    tracks, pos, records = zip(*results, strict=True)
    record = tuple(np.concatenate(cols) for cols in zip(*records, strict=True))
    return np.concatenate(tracks), np.concatenate(pos), unmatched, left, record


def reidentifiable(tracker: Tracker, ctx: FrameContext, pool, cand, iou, sim, motion_valid):
    """(m, n) gamma_k: False for the pairs of a lost track and a detection that do not overlap
    but lie inside the track's Kalman gate (squared Mahalanobis distance of the box centre,
    2 degrees of freedom, at most ``reidentify_chi2``) and look alike (cosine at least
    ``reidentify_similarity``, and a posterior of the same person at least
    ``reidentify_probability`` under this sequence's calibration,
    :mod:`polycepta.tracking.calibration`, and no other pair of its row or column more alike):
    those are judged on appearance alone, as a DeepSORT-style re-identification, where the
    motion gate would forbid them."""
    cfg = tracker.config
    valid = pair_mask(motion_valid, *iou.shape).copy()
    # Only lost tracks' pairs that do not overlap and look alike are candidates.
    candidate = (tracker._state[pool] == LOST)[:, None] & (iou <= 0.0)
    candidate &= sim >= cfg.reidentify_similarity
    rows = np.flatnonzero(candidate.any(axis=1))
    if len(rows) == 0:
        return valid
    mean, cov = tracker.kalman.project(tracker._mean[pool[rows]], tracker._cov[pool[rows]])
    centres = ctx.boxes[ctx.high[cand]]
    centres = (centres[:, :2] + centres[:, 2:]) / 2.0  # (n, 2)
    diff = centres[None, :, :] - mean[:, None, :2]  # (r, n, 2)
    squared = np.einsum("rni,rij,rnj->rn", diff, np.linalg.inv(cov[:, :2, :2]), diff)
    admit = candidate[rows] & (squared <= cfg.reidentify_chi2)
    alike = sim[rows]  # (r, n)
    # A cosine is worth what this sequence says it is: a backbone whose different people
    # also score 0.8 (generic ImageNet features) must not re-identify by that floor alone.
    admit &= tracker.calibration.probability(alike) >= cfg.reidentify_probability
    # Unambiguous only: a look-alike that another track resembles more, or that resembles
    # the track less than another detection does, is no re-identification.
    admit &= (alike >= sim.max(axis=0)) & (alike >= alike.max(axis=1, keepdims=True))
    valid[rows] &= ~admit
    return valid


def buffered_iou(tracker: Tracker, ctx: FrameContext, pool, cand) -> np.ndarray:
    """(len(pool), len(cand)) IoU of boxes widened by ``b`` of their size on every side
    (C-BIoU, Yang et al. 2023), ``b = iou_buffer + iou_buffer_per_second * seconds since the
    track's box was last measured``: the longer a prediction has gone unchecked, and the
    lower the frame rate, the farther the person may be from it."""
    cfg = tracker.config
    seconds = (ctx.now - tracker._last[pool]) / tracker.frame_rate
    buffer = (cfg.iou_buffer + cfg.iou_buffer_per_second * seconds)[:, None, None]
    tracks = _widen(ctx.track_boxes[pool][:, None, :], buffer)  # (m, 1, 4)
    dets = ctx.boxes[ctx.high[cand]]
    dets = _widen(np.broadcast_to(dets[None], (len(pool), *dets.shape)), buffer)  # (m, n, 4)
    lo, hi = np.maximum(tracks[..., :2], dets[..., :2]), np.minimum(tracks[..., 2:], dets[..., 2:])
    inter = np.prod(np.clip(hi - lo, 0.0, None), axis=-1)
    area_t = np.prod(tracks[..., 2:] - tracks[..., :2], axis=-1)
    area_d = np.prod(dets[..., 2:] - dets[..., :2], axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.nan_to_num(inter / (area_t + area_d - inter))


def _widen(boxes: np.ndarray, buffer: np.ndarray) -> np.ndarray:
    """(..., 4) x1y1x2y2 boxes grown by ``buffer`` (broadcast) of their width and height."""
    size = boxes[..., 2:] - boxes[..., :2]
    grow = np.concatenate([size, size], axis=-1) * buffer * np.array([-1, -1, 1, 1])
    return boxes + grow


def recover(tracker: Tracker, ctx: FrameContext, pool: np.ndarray, cand: np.ndarray):
    """OC-SORT's observation-centric recovery: tracks left unmatched by stage 1 against the
    detections left, with the IoU of each track's last *observed* box instead of its
    prediction (a prediction that drifted through an occlusion no longer overlaps the person
    it lost), fused with appearance by the same rule; pairs under ``recover_iou`` are not
    considered."""
    observed = iou_matrix(tracker._observed[pool], ctx.boxes[ctx.high[cand]])
    observed = np.where(observed >= tracker.config.recover_iou, observed, 0.0)
    return match_fused(tracker, ctx, pool, cand, recovering=observed)


def match_fused(
    tracker: Tracker, ctx: FrameContext, pool: np.ndarray, cand: np.ndarray, recovering=None
):
    """Tracks ``pool`` (rows) vs the high detections at positions ``cand``, fused cost:
    matched rows (k,), their positions in ``high`` (k,), unmatched rows, unmatched
    positions in ``high``, and the Association columns. ``recovering`` (len(pool),
    len(cand)): the overlap to use instead of the predicted boxes' (:func:`recover`). With
    a calibration (``FusionConfig.calibrate``), the rule sees each cosine as the probability
    of the same person in this sequence, and the frame's pairs teach the calibration."""
    cfg = tracker.config
    scores, cls, high = ctx.scores, ctx.cls, ctx.high[cand]
    det_emb, det_valid, now = ctx.det_emb[cand], ctx.det_valid[cand], ctx.now
    if recovering is not None:
        iou = recovering
    elif cfg.iou_buffer > 0 or cfg.iou_buffer_per_second > 0:
        iou = buffered_iou(tracker, ctx, pool, cand)
    else:
        iou = ctx.iou_high[np.ix_(pool, cand)]
    cost_k = motion_cost_from_iou(iou, score_weights(tracker, scores[high]))
    if cfg.motion_valid_frames is None:
        motion_valid = np.ones(len(pool), dtype=bool)
    else:
        recent = now - tracker._last[pool] <= cfg.motion_valid_frames
        motion_valid = (tracker._state[pool] != LOST) | recent
    sim = None
    track_exists = np.zeros(len(pool), dtype=bool)
    gaps = now - tracker._seen[pool]  # the age of each track's appearance, in frames
    if len(pool) and det_valid.any():
        # The cue gives the (m, n) similarity itself: a gallery compares pair by pair.
        pair_sim, track_exists = tracker.appearance.similarity(tracker._id[pool], det_emb, gaps)
        if cfg.appearance_lost_only:
            track_exists = track_exists & (tracker._state[pool] == LOST)
        if track_exists.any():
            sim = pair_sim
    if cfg.reidentify_chi2 is not None and sim is not None and recovering is None:
        motion_valid = reidentifiable(tracker, ctx, pool, cand, iou, sim, motion_valid)
    weighed = sim
    if sim is not None and tracker.calibration is not None:
        if tracker.fusion.calibrate:
            weighed = tracker.calibration.probability(sim)
        if recovering is None:
            valid = track_exists[:, None] & det_valid[None, :]
            tracker.calibration.observe(sim, iou, valid)
    evidence = PairEvidence(
        motion_cost=cost_k,
        iou=iou,
        similarity=np.zeros_like(cost_k) if weighed is None else weighed,
        motion_valid=motion_valid,
        track_has_appearance=track_exists,
        det_has_appearance=det_valid,
        appearance_age=gaps / tracker.frame_rate,
        motion_age=(now - tracker._last[pool]) / tracker.frame_rate,
        det_score=scores[high],
    )
    if tracker.pair_log is not None and recovering is None:
        tracker.pair_log(
            now,
            tracker._id[pool],
            tracker._observed[pool],
            tracker._last[pool],
            ctx.boxes[high],
            evidence,
        )
    fused = fused_cost(evidence, tracker.fusion, tracker.pair_scorer)
    fused = class_mask(tracker, fused, pool, high, cls)
    matches, u_pool, u_high = linear_assignment(fused, cfg.match_thresh_high)
    if sim is not None:
        sim = np.where(track_exists[:, None] & det_valid[None, :], sim, np.nan)
    tracks, pos = pool[matches[:, 0]], matches[:, 1]
    record = stage_records(
        STAGE_HIGH, tracker._id[tracks], high[pos], matches, cost_k, sim, fused, det_valid[pos]
    )
    return tracks, cand[pos], pool[u_pool], cand[u_high], record


def match_iou(
    tracker: Tracker, stage, ctx: FrameContext, tracks, det_idx, fuse_score, threshold, seen
):
    """Stages 2 and 3: ``tracks`` (rows) vs detections ``det_idx`` with 1 - IoU (times the
    detection score with ``fuse_score`` and the config's ``fuse_score``).

    seen: (len(det_idx),) bool, the detection's crop updates the track's appearance.
    Returns matched track rows (k,), matched positions in ``det_idx`` (k,), unmatched track
    rows, unmatched positions, and the stage's Association columns.
    """
    weights = score_weights(tracker, ctx.scores[det_idx]) if fuse_score else None
    cost = motion_cost(ctx.track_boxes[tracks], ctx.boxes[det_idx], weights)
    cost = class_mask(tracker, cost, tracks, det_idx, ctx.cls)
    matches, u_tracks, u_dets = linear_assignment(cost, threshold)
    rows, pos = tracks[matches[:, 0]], matches[:, 1]
    record = stage_records(
        stage, tracker._id[rows], det_idx[pos], matches, cost, None, cost, seen[pos]
    )
    return rows, pos, tracks[u_tracks], u_dets, record
