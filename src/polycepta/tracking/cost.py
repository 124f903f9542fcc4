"""Cost matrices for association: IoU, appearance similarity and the paper's gated fusion.

Orientation: every matrix here is ``(m, n)``, tracks by detections. The paper writes its
matrices ``(n, m)`` (detections by tracks, ``M_p = X_t X_hat_t^T``); the formulas are element-wise,
so only the transpose differs.

Trajectory cost: the paper takes ``C_k`` from the host tracker. In 2D the host here is ByteTrack,
whose cost is ``1 - IoU`` between the Kalman-predicted track box and the detection box
(:func:`motion_cost`), in [0, 1], lower is better.
"""

from __future__ import annotations

import numpy as np

from polycepta.boxes import iou_matrix
from polycepta.tracking.config import FusionConfig
from polycepta.vectors import l2_normalise as normalise_rows

# Cost of a pair that may not be matched; linear_assignment never picks it.
FORBIDDEN = np.inf
# Rows with a smaller norm count as zero vectors when normalising embeddings (similarity 0).


def motion_cost(
    track_boxes: np.ndarray, det_boxes: np.ndarray, det_scores: np.ndarray | None = None
) -> np.ndarray:
    """The tracker's trajectory cost C_k: (m, 4), (n, 4) x1y1x2y2 -> (m, n) ``1 - IoU``.

    det_scores: (n,) in [0, 1]; when given, ByteTrack's ``fuse_score``: ``1 - IoU * score``.
    """
    return motion_cost_from_iou(iou_matrix(track_boxes, det_boxes), det_scores)


def motion_cost_from_iou(iou: np.ndarray, det_scores: np.ndarray | None = None) -> np.ndarray:
    """:func:`motion_cost` from an IoU matrix (m, n) already computed."""
    if det_scores is not None:
        iou = iou * np.asarray(det_scores, dtype=np.float64)[None, :]
    return 1.0 - iou


def appearance_similarity(track_emb: np.ndarray, det_emb: np.ndarray) -> np.ndarray:
    """Cosine similarity M_p: track_emb (m, d), det_emb (n, d) -> (m, n) in [-1, 1].

    Rows are L2-normalised first; an all-zero row has similarity 0 with everything.
    """
    track_emb, det_emb = np.asarray(track_emb), np.asarray(det_emb)
    if track_emb.shape[1] != det_emb.shape[1]:
        raise ValueError(f"embedding sizes differ: {track_emb.shape} vs {det_emb.shape}")
    a, b = normalise_rows(track_emb), normalise_rows(det_emb)
    return a @ b.T


def fuse_costs(
    motion_cost: np.ndarray,
    appearance_sim: np.ndarray,
    motion_valid: np.ndarray,
    appearance_valid: np.ndarray,
    track_state_exists: np.ndarray,
    config: FusionConfig,
    alpha: np.ndarray | float | None = None,
) -> np.ndarray:
    """The paper's adaptive gated fusion, per (track, detection) pair.

    Args:
        motion_cost: (m, n) C_k, trajectory cost (1 - IoU), lower is better.
        appearance_sim: (m, n) M_p, cosine similarity of predicted track appearance and
            detection embedding; ignored (may be NaN) where the appearance cue is unavailable.
        motion_valid: (m,) or (m, n) bool, gamma_k: the track has a valid motion estimate.
        appearance_valid: (n,) bool, the detection has a valid embedding (crop usable).
        track_state_exists: (m,) bool, the track has an appearance prediction.
        config: alpha, beta_p, beta_k, motion_gate.
        alpha: the trajectory weight to use instead of ``config.alpha``, a number or an array
            broadcasting to (m, n) (one weight per track, (m, 1), or per pair).

    Returns:
        (m, n) C_fuse = W_k * C~_k + W_p * C~_p with C~_k = min(C_k, beta_k) / beta_k and
        C~_p = (1 - max(M_p, beta_p)) / (1 - beta_p), in [0, 1]. Weights per pair:
        (alpha, 1 - alpha) when both cues exist (gamma_p = appearance_valid and state exists),
        (1, 0) trajectory only, (0, 1) appearance only. A pair with neither cue costs
        ``FORBIDDEN`` (+inf): nothing supports it. With ``config.motion_gate``, pairs with
        a valid motion estimate and C_k >= beta_k are ``FORBIDDEN`` too.
    """
    motion_cost = np.asarray(motion_cost, dtype=np.float64)
    m, n = motion_cost.shape
    appearance_sim = np.asarray(appearance_sim, dtype=np.float64)
    motion_valid = np.asarray(motion_valid, dtype=bool)
    if motion_valid.ndim == 1:
        motion_valid = motion_valid[:, None]
    gamma_k = np.broadcast_to(motion_valid, (m, n))
    gamma_p = np.asarray(track_state_exists, dtype=bool).reshape(m, 1) & np.asarray(
        appearance_valid, dtype=bool
    ).reshape(1, n)
    beta_k, beta_p = config.beta_k, config.beta_p
    alpha = config.alpha if alpha is None else alpha

    cost_k = np.minimum(motion_cost, beta_k) / beta_k
    with np.errstate(invalid="ignore"):
        cost_p = (1.0 - np.maximum(appearance_sim, beta_p)) / (1.0 - beta_p)

    # np.where (not 0 * cost) so that a NaN in an unavailable cue cannot leak into the sum.
    fused = np.where(
        gamma_k & gamma_p,
        alpha * cost_k + (1.0 - alpha) * cost_p,
        np.where(gamma_k, cost_k, np.where(gamma_p, cost_p, FORBIDDEN)),
    )
    if config.motion_gate:
        fused = np.where(gamma_k & (motion_cost >= beta_k), FORBIDDEN, fused)
    return fused


def margin_over_rivals(sim: np.ndarray) -> np.ndarray:
    """(m, n): each entry minus the largest other entry of its row (+inf where it has none);
    entries that take no part are -inf (their own margins are meaningless)."""
    m, n = sim.shape
    if n < 2:
        return np.full((m, n), np.inf)
    top2 = -np.partition(-sim, 1, axis=1)[:, :2]  # (m, 2): best, second best of each row
    is_best = sim >= top2[:, :1]
    rival = np.where(is_best, top2[:, 1:2], top2[:, :1])
    with np.errstate(invalid="ignore"):
        margin = sim - rival
    return np.where(np.isneginf(rival), np.inf, margin)


def clear_by_motion(
    iou: np.ndarray, stale: np.ndarray, clear_iou: float, apart_iou: float
) -> np.ndarray:
    """Detections whose match needs no appearance, (n,) bool, from the IoU of every track with
    every detection (m, n) and whether each track's appearance is stale (m,) bool.

    A detection is clear when exactly one track overlaps it at IoU > ``apart_iou``, at IoU >=
    ``clear_iou``, that track overlaps no other detection at IoU > ``apart_iou``, and its
    appearance is not stale: no other candidate exists for either side of the pair.
    """
    m, n = iou.shape
    if m == 0 or n == 0:
        return np.zeros(n, dtype=bool)
    overlaps = iou > apart_iou  # (m, n)
    best = iou.argmax(axis=0)  # (n,) the best track of each detection
    return (
        (overlaps.sum(axis=0) == 1)
        & (iou[best, np.arange(n)] >= clear_iou)
        & (overlaps.sum(axis=1)[best] == 1)
        & ~np.asarray(stale, dtype=bool)[best]
    )
