"""Association rules: how stage 1 turns motion and appearance evidence into one cost per pair.

Every rule is a pure function of a :class:`PairEvidence` (tracks by detections, ``(m, n)``)
and a :class:`~polycepta.tracking.config.FusionConfig`, returning an ``(m, n)`` cost where
lower is better and :data:`FORBIDDEN` (+inf) may never be matched; the assignment then keeps
pairs at or below ``match_thresh_high``. Rules (``FusionConfig.rule``):

- ``paper``: the paper's adaptive gated fusion (Section "Integration into MOT Benchmarks:
  Adaptive Gated Fusion"): ``alpha * C~_k + (1 - alpha) * C~_p``
  (:func:`polycepta.tracking.cost.fuse_costs`, unchanged).
- ``min``: BoT-SORT's rule (Aharon et al. 2022, Eq. 12-13), re-implemented: the appearance
  distance ``(1 - cos) / 2`` counts only for pairs inside an IoU gate and under an appearance
  threshold, and the pair's cost is the smaller of it and the motion cost. Appearance can
  then only lower a cost, never raise a good overlap's.
- ``elapsed`` (ours): the paper's weighted fusion with the motion weight of each track set
  from the seconds since its box was last measured (:func:`elapsed_alpha`): a track followed
  frame by frame gets the frame-rate weight, a lost one leans on appearance as a low frame
  rate would. The frame rate enters as time, not as a switch between two settings.
- ``evidence`` (ours): ``elapsed`` with each pair's appearance weighed by what it is worth
  (:func:`pair_reliability`): how clearly its similarity stands above the other candidates
  of its row and column (an appearance that fits two detections equally well says nothing
  about which is which) and how long ago the track's appearance was taught, in seconds.
- ``learned`` (ours): ``1 - p`` with ``p`` the probability that the pair is one person, from a
  logistic regression over the pair's evidence (:mod:`polycepta.tracking.pair_scorer`) fitted
  on the pairs the tracker met on the training halves; the motion gate as ``paper``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from polycepta.tracking.config import FUSION_RULES, FusionConfig
from polycepta.tracking.cost import FORBIDDEN, fuse_costs, margin_over_rivals
from polycepta.tracking.pair_scorer import PairInputs, PairScorer


@dataclass(frozen=True)
class PairEvidence:
    """What stage 1 knows of every (track, detection) pair.

    Attributes:
        motion_cost: (m, n) C_k, ``1 - IoU`` (times the detection score with ``fuse_score``).
        iou: (m, n) IoU of the predicted track box and the detection box.
        similarity: (m, n) cosine of the track's expected appearance and the detection's
            embedding; meaningful only where ``appearance_valid``.
        motion_valid: (m,) or (m, n) bool, gamma_k: the track's Kalman estimate is usable
            (for this pair).
        track_has_appearance: (m,) bool, the track has an expected appearance.
        det_has_appearance: (n,) bool, the detection has a usable embedding.
        appearance_age: (m,) seconds since a crop last taught each track's appearance.
        motion_age: (m,) seconds since each track's box was last measured (one frame
            interval for a track matched in the previous frame).
        det_score: (n,) detection scores in [0, 1] (``learned``), or None (all 1).
    """

    motion_cost: np.ndarray
    iou: np.ndarray
    similarity: np.ndarray
    motion_valid: np.ndarray
    track_has_appearance: np.ndarray
    det_has_appearance: np.ndarray
    appearance_age: np.ndarray
    motion_age: np.ndarray
    det_score: np.ndarray | None = None

    @property
    def appearance_valid(self) -> np.ndarray:
        """(m, n) bool, gamma_p: both sides of the pair have an appearance."""
        tracks = np.asarray(self.track_has_appearance, bool).reshape(-1, 1)
        return tracks & np.asarray(self.det_has_appearance, bool).reshape(1, -1)


def pair_mask(valid, m: int, n: int) -> np.ndarray:
    """A per-track (m,) or per-pair (m, n) bool mask as (m, n)."""
    valid = np.asarray(valid, dtype=bool)
    return np.broadcast_to(valid[:, None] if valid.ndim == 1 else valid, (m, n))


def fused_cost(
    evidence: PairEvidence, config: FusionConfig, scorer: PairScorer | None = None
) -> np.ndarray:
    """The stage-1 cost (m, n) of ``config.rule`` (one of :data:`FUSION_RULES`); ``scorer``
    serves the ``learned`` rule."""
    if config.rule == "paper":
        return _paper(evidence, config)
    if config.rule == "elapsed":
        return _paper(evidence, config, alpha=elapsed_alpha(evidence.motion_age, config))
    if config.rule == "min":
        return _min_rule(evidence, config)
    if config.rule == "evidence":
        return _evidence(evidence, config)
    if config.rule == "learned":
        if scorer is None:
            raise ValueError("the learned rule needs a pair scorer")
        return _learned(evidence, config, scorer)
    raise ValueError(f"unknown fusion rule {config.rule!r}: one of {', '.join(FUSION_RULES)}")


def elapsed_alpha(motion_age: np.ndarray, config: FusionConfig) -> np.ndarray:
    """(m, 1) motion weight of each track from the seconds since its box was last measured:
    ``alpha_high`` at ``1 / frame_rates[1]`` s and less, ``alpha`` at ``1 / frame_rates[0]``
    s and more, linear in log(seconds) between. A track followed frame by frame gets the
    frame-rate rule of ``FusionConfig.at_frame_rate``; a lost one, whose prediction has
    drifted for longer, leans on appearance as a low frame rate would."""
    low, high = config.frame_rates
    alpha_high = config.alpha if config.alpha_high is None else config.alpha_high
    seconds = np.maximum(np.asarray(motion_age, dtype=np.float64), 1e-6)
    t = (np.log(1.0 / low) - np.log(seconds)) / (np.log(1.0 / low) - np.log(1.0 / high))
    t = np.clip(t, 0.0, 1.0)
    return (config.alpha + t * (alpha_high - config.alpha)).reshape(-1, 1)


def _paper(ev: PairEvidence, config: FusionConfig, alpha=None) -> np.ndarray:
    """The paper's fusion; ``alpha`` (m, 1) or (m, n): weights per track or pair."""
    return fuse_costs(
        ev.motion_cost,
        ev.similarity,
        ev.motion_valid,
        ev.det_has_appearance,
        ev.track_has_appearance,
        config,
        alpha=alpha,
    )


def appearance_distance(similarity: np.ndarray) -> np.ndarray:
    """Cosine similarity in [-1, 1] -> BoT-SORT's appearance distance ``(1 - cos) / 2``."""
    return (1.0 - similarity) / 2.0


def pair_reliability(ev: PairEvidence, config: FusionConfig) -> np.ndarray:
    """(m, n) in [0, 1]: how much the appearance of each pair is worth (the ``evidence`` rule).

    ``exp(-age / age_seconds)`` for the age of the track's appearance, times the pair's margin
    ``min(sim - best other sim in its row, sim - best other sim in its column)`` over
    ``config.margin``, clipped to [0, 1]; candidates are the pairs inside the IoU gate with an
    appearance. A pair with no rival gets the full margin.
    """
    m, n = ev.iou.shape
    inside = ev.appearance_valid & (ev.iou > 0.0)
    sim = np.where(inside, ev.similarity, -np.inf)
    margin = np.minimum(margin_over_rivals(sim), margin_over_rivals(sim.T).T)
    if config.margin > 0:
        margin_weight = np.clip(margin / config.margin, 0.0, 1.0)
    else:
        margin_weight = np.ones((m, n))
    age = np.asarray(ev.appearance_age, dtype=np.float64).reshape(m, 1)
    freshness = np.exp(-np.maximum(age, 0.0) / config.age_seconds)
    return np.where(inside, margin_weight * freshness, 0.0)


def _evidence(ev: PairEvidence, config: FusionConfig) -> np.ndarray:
    """The weighted fusion with a weight per pair: the track's :func:`elapsed_alpha`, moved
    towards motion alone (weight 1) as the pair's appearance is worth less
    (:func:`pair_reliability`): ``alpha_ij = 1 - (1 - alpha_i) * r_ij``."""
    reliability = pair_reliability(ev, config)
    alpha = 1.0 - (1.0 - elapsed_alpha(ev.motion_age, config)) * reliability
    return _paper(ev, config, alpha=alpha)


def _min_rule(ev: PairEvidence, config: FusionConfig) -> np.ndarray:
    """``min(C_k, D_p)`` inside the IoU gate; D_p = (1 - cos) / 2 under the appearance
    threshold."""
    cost_k = np.asarray(ev.motion_cost, dtype=np.float64)
    m, n = cost_k.shape
    gamma_k = pair_mask(ev.motion_valid, m, n)
    valid = ev.appearance_valid & (ev.iou >= config.proximity_iou)
    dist = appearance_distance(np.where(valid, ev.similarity, -1.0))
    dist = np.where(valid & (dist <= config.appearance_thresh), dist, 1.0)
    fused = np.where(gamma_k, np.minimum(cost_k, dist), np.where(valid, dist, FORBIDDEN))
    if config.motion_gate:
        fused = np.where(gamma_k & (ev.iou <= 0.0), FORBIDDEN, fused)
    return fused


def pair_inputs(ev: PairEvidence) -> PairInputs:
    """The scorer's view of the evidence."""
    m, n = ev.iou.shape
    score = np.ones(n) if ev.det_score is None else np.asarray(ev.det_score, dtype=np.float64)
    return PairInputs(
        iou=ev.iou,
        similarity=ev.similarity,
        appearance_valid=ev.appearance_valid,
        motion_seconds=np.asarray(ev.motion_age, dtype=np.float64).reshape(m),
        appearance_seconds=np.asarray(ev.appearance_age, dtype=np.float64).reshape(m),
        score=score,
    )


def _learned(ev: PairEvidence, config: FusionConfig, scorer: PairScorer) -> np.ndarray:
    """``1 - p`` per pair; a pair whose track has a motion estimate and whose boxes do not
    overlap stays forbidden (``motion_gate``), as in the paper's rule."""
    m, n = ev.iou.shape
    cost = 1.0 - scorer.probability(pair_inputs(ev))
    if config.motion_gate:
        gamma_k = pair_mask(ev.motion_valid, m, n)
        cost = np.where(gamma_k & (ev.iou <= 0.0), FORBIDDEN, cost)
    return cost
