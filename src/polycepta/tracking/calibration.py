"""What a cosine is worth in this sequence: appearance similarity calibrated online.

The same cosine means different things in different footage. Measured over the shared
sequences with the shipped backbone (pairs that motion alone settles, against pairs of one
frame that cannot be the same person): MOT16-09's same-person pairs average 0.74 (10th
percentile 0.48) and its different-person pairs 0.23, TUD-Stadtmitte's 0.85 and 0.45 (99th
percentile 0.75), so a cosine of 0.6 is strong evidence for a match in one and against it in
the other. A fixed map from cosine to cost cannot be right for both.

:class:`SimilarityCalibration` keeps, for the sequence being tracked, the mean and variance
of two populations of stage-1 cosines, learnt without labels: *same* (a track and the
detection that are each other's best overlap at IoU >= ``same_iou``) and *different* (pairs
that do not overlap at all, in one frame: two people). A pair's cosine ``s`` then becomes
the posterior of "same" under two Gaussians with equal priors,
``p = sigmoid(log N(s; mu_same, sd_same) - log N(s; mu_diff, sd_diff))``, which the fusion
rules take in place of the cosine. Both populations start from a prior (fitted on the
training halves, ``prior_count`` pseudo-observations each), so the first frames are usable.
Only past frames teach it: the frame being associated is scored with what came before.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_MIN_SD = 0.02  # a population's spread never collapses below this (a few identical pairs)
_LOG_ODDS_LIMIT = 12.0  # |log-likelihood ratio| beyond this is certainty either way


@dataclass(frozen=True)
class CalibrationConfig:
    """Priors and the rule that picks the two populations.

    Attributes:
        same_mean, same_sd, diff_mean, diff_sd: prior cosine distribution of same-person and
            different-person pairs (the training halves' pooled values, shipped backbone).
        prior_count: pseudo-observations each prior counts as.
        same_iou: a mutual best overlap at least this high counts as the same person.
    """

    same_mean: float = 0.78
    same_sd: float = 0.14
    diff_mean: float = 0.32
    diff_sd: float = 0.16
    prior_count: float = 20.0
    same_iou: float = 0.6


def _prior(count: float, mean: float, sd: float) -> list[float]:
    return [count, count * mean, count * (sd**2 + mean**2)]


class SimilarityCalibration:
    """Running two-population model of stage-1 cosines for one sequence (see module doc)."""

    def __init__(self, config: CalibrationConfig | None = None):
        self.config = config or CalibrationConfig()
        self.reset()

    def reset(self) -> None:
        c = self.config
        # Per population: count, sum, sum of squares (sufficient statistics), prior included.
        self._stats = np.array(
            [
                _prior(c.prior_count, c.same_mean, c.same_sd),
                _prior(c.prior_count, c.diff_mean, c.diff_sd),
            ]
        )

    def moments(self) -> np.ndarray:
        """(2, 2): mean and standard deviation of the same and the different population."""
        count, total, squares = self._stats.T
        mean = total / count
        sd = np.sqrt(np.maximum(squares / count - mean**2, _MIN_SD**2))
        return np.stack([mean, sd], axis=1)

    def probability(self, similarity: np.ndarray) -> np.ndarray:
        """Cosines (m, n) -> posterior of the same person (m, n) in (0, 1)."""
        (mu_s, sd_s), (mu_d, sd_d) = self.moments()
        s = np.asarray(similarity, dtype=np.float64)
        log_odds = (
            np.log(sd_d / sd_s) - 0.5 * ((s - mu_s) / sd_s) ** 2 + 0.5 * ((s - mu_d) / sd_d) ** 2
        )
        return 1.0 / (1.0 + np.exp(-np.clip(log_odds, -_LOG_ODDS_LIMIT, _LOG_ODDS_LIMIT)))

    def observe(self, similarity: np.ndarray, iou: np.ndarray, valid: np.ndarray) -> None:
        """Learn from one frame's stage-1 pairs: similarity, iou and valid (m, n)."""
        m, n = iou.shape
        if m == 0 or n == 0:
            return
        rows = np.arange(m)
        best_det = iou.argmax(axis=1)
        best_track = iou.argmax(axis=0)
        mutual = (best_track[best_det] == rows) & (iou[rows, best_det] >= self.config.same_iou)
        same = np.zeros((m, n), dtype=bool)
        same[rows[mutual], best_det[mutual]] = True
        for index, chosen in enumerate((same & valid, (iou <= 0.0) & valid)):
            values = similarity[chosen]
            self._stats[index] += [len(values), values.sum(), (values**2).sum()]
