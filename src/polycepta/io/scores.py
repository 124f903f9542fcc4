"""Detection scores mapped to [0, 1] for the tracker: a :class:`ScoreRule` (an optional cut on
the raw score, then identity, a logistic or a constant), and the automatic rule chosen from a
detections file's scores (:func:`auto_score_rule`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from polycepta.structures import BoxTable

SCORE_TRANSFORMS = ("identity", "logistic", "constant")
# A logistic that sends more than this share of the rows above SATURATED leaves the tracker's
# two score stages nothing to separate (ACF margins reach ~127: 98% of the rows map above 0.99).
_SATURATED, _SATURATED_SHARE = 0.99, 0.5
_MEDIAN_TARGET_LOGIT = float(np.log(9.0))  # the median margin maps to 0.9


@dataclass(frozen=True)
class ScoreRule:
    """How raw detection scores become scores in [0, 1].

    Attributes:
        min_score: rows with raw score below this are dropped; None keeps every row.
        transform: "identity" keeps the raw score (it must already lie in [0, 1]); "logistic"
            maps it through 1 / (1 + exp(-s)), which is monotone and sends the DPM decision
            boundary (raw 0) to 0.5.
        scale: the logistic takes raw / scale. Detectors whose margins run far past a few
            units (ACF reaches ~127) saturate at 1 with scale 1 and lose their ranking.
        "constant" sets every kept row's score to 1: for files whose scores are flags (only
            0 and 1, or a single value), not confidences.
    """

    min_score: float | None = None
    transform: Literal["identity", "logistic", "constant"] = "identity"
    scale: float = 1.0

    def __post_init__(self) -> None:
        if self.transform not in SCORE_TRANSFORMS:
            raise ValueError(f"unknown score transform {self.transform!r}")
        if not self.scale > 0:
            raise ValueError(f"score scale must be > 0, got {self.scale}")

    @classmethod
    def auto(cls, scores: np.ndarray) -> ScoreRule:
        """See :func:`auto_score_rule`."""
        return auto_score_rule(scores)

    def describe(self) -> str:
        """One line for reports, e.g. ``raw score >= 0; score -> 1/(1+exp(-score))``."""
        cut = "no score cut" if self.min_score is None else f"raw score >= {self.min_score:g}"
        divided = "score" if self.scale == 1.0 else f"score/{self.scale:g}"
        mapping = {
            "identity": "scores unchanged",
            "constant": "every score set to 1 (the file's scores are flags, not confidences)",
            "logistic": f"score -> 1/(1+exp(-{divided}))",
        }[self.transform]
        return f"{cut}; {mapping}"


def auto_score_rule(scores: np.ndarray, min_score: float | None = None) -> ScoreRule:
    """The rule for a detection file's raw scores (N,); with ``min_score``, the rule cuts there
    and its mapping is chosen from the rows it keeps.

    Scores already in [0, 1] (e.g. Faster R-CNN) are kept as they are. Otherwise they are raw
    detector margins (DPM, ACF): every row is kept and squashed with the logistic, which
    sends the detector's decision boundary (raw 0) to 0.5, so the tracker's two-stage
    association sees the rows below the boundary as its low-score detections. Measured with
    motion only on the training halves of the shared sequences (bench/tune_tracker.py):
    keeping every row gave HOTA 39.6 / IDF1 51.2 against 39.2 / 50.7 for the peers' rule
    (``ScoreRule(min_score=0, transform="logistic")``, see ``shared/benchmarks/peers.md``).

    Two cases are recognised on top: scores that take at most two values among 0 and 1 are
    flags, not confidences (all rows would otherwise fall below the low-score threshold or
    above the high one together): every row is kept with score 1. And margins the logistic
    saturates (more than half the rows above 0.99, as ACF's) are divided by a scale that
    sends their median to 0.9, so that the score stages still separate weak from strong rows.
    """
    scores = np.asarray(scores, dtype=np.float64)
    if min_score is not None:
        return replace(auto_score_rule(scores[scores >= min_score]), min_score=min_score)
    if scores.size == 0:
        return ScoreRule()
    if set(np.unique(scores).tolist()) <= {0.0, 1.0}:
        return ScoreRule(transform="constant")
    if scores.min() >= 0.0 and scores.max() <= 1.0:
        return ScoreRule(min_score=None, transform="identity")
    saturated = np.mean(1.0 / (1.0 + np.exp(-scores)) > _SATURATED) > _SATURATED_SHARE
    if saturated:
        scale = float(np.median(scores)) / _MEDIAN_TARGET_LOGIT
        return ScoreRule(min_score=None, transform="logistic", scale=max(scale, 1.0))
    return ScoreRule(min_score=None, transform="logistic")


def resolve_score_rule(
    rule: ScoreRule | Literal["auto"] | Callable[[np.ndarray], ScoreRule] | None,
    scores: np.ndarray,
) -> ScoreRule | None:
    """The rule to apply to a file whose raw scores are ``scores``: "auto" is
    :func:`auto_score_rule` on them, a function of the scores is called on them (e.g.
    ``functools.partial(auto_score_rule, min_score=0)``), a ScoreRule or None is returned."""
    if isinstance(rule, str):
        if rule != "auto":
            raise ValueError(f"score rule must be 'auto', a ScoreRule or a function: {rule!r}")
        return auto_score_rule(scores)
    if callable(rule):
        return rule(scores)
    return rule


def apply_score_rule(table: BoxTable, rule: ScoreRule) -> BoxTable:
    """Drop rows under ``rule.min_score``, then map the remaining scores into [0, 1]."""
    if rule.min_score is not None:
        table = table.select(table.score >= rule.min_score)
    if rule.transform == "logistic":
        logistic = 1.0 / (1.0 + np.exp(-table.score / rule.scale))
        table = replace(table, score=logistic, _frame_index=None)
    elif rule.transform == "constant":
        table = replace(table, score=np.ones_like(table.score), _frame_index=None)
    return table
