"""A learned pair scorer: the probability that a (track, detection) pair is one person.

The ``learned`` stage-1 rule (:mod:`polycepta.tracking.fusion`) replaces the paper's weighted
sum of a motion cost and an appearance cost by ``1 - p``, with ``p`` a logistic regression over
a handful of scale-free pair features (:data:`FEATURES`). A weighted sum needs one weight for
every sequence; the regression instead learns how much a cosine is worth given what else is
known of the pair: how far it stands above its rivals, how long ago the track was measured and
taught (in seconds, so the frame rate enters as time), and how well the boxes overlap. It is
fitted on pairs the tracker itself met on the training halves (``bench/pair_scorer.py``), each
labelled by the ground truth.

Glossary: ``m`` tracks, ``n`` detections, ``F = len(FEATURES)``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from polycepta.structures import PolyceptaError
from polycepta.tracking.cost import margin_over_rivals

# Seconds are floored before the log so that a zero age stays finite; 1 ms is far below one
# frame interval at any frame rate we meet.
_MIN_SECONDS = 1e-3

FEATURES = (
    "iou",
    "similarity",
    "has_appearance",
    "similarity_margin_row",
    "similarity_margin_column",
    "iou_margin_row",
    "iou_margin_column",
    "log_motion_seconds",
    "log_appearance_seconds",
    "score",
    "iou_x_log_motion_seconds",
    "similarity_x_log_appearance_seconds",
    "similarity_x_iou",
)

SHIPPED_SCORER = Path(__file__).resolve().parent.parent / "models" / "pair_scorer.json"


@dataclass(frozen=True)
class PairInputs:
    """What the scorer reads of every pair; see :class:`polycepta.tracking.fusion.PairEvidence`.

    Attributes:
        iou: (m, n) IoU of the predicted track box and the detection.
        similarity: (m, n) cosine; meaningful where ``appearance_valid``.
        appearance_valid: (m, n) bool, both sides have an appearance.
        motion_seconds: (m,) seconds since each track's box was last measured.
        appearance_seconds: (m,) seconds since a crop last taught each track's appearance.
        score: (n,) detection scores in [0, 1].
    """

    iou: np.ndarray
    similarity: np.ndarray
    appearance_valid: np.ndarray
    motion_seconds: np.ndarray
    appearance_seconds: np.ndarray
    score: np.ndarray


def rival_margin(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(m, n): each valid entry minus the largest other valid entry of its row, clipped to
    [-1, 1]; 1 where the row has no other valid entry (no rival), 0 where invalid."""
    margin = margin_over_rivals(np.where(valid, values, -np.inf))
    return np.where(valid, np.clip(margin, -1.0, 1.0), 0.0)


def pair_features(inputs: PairInputs) -> np.ndarray:
    """(m, n, F) features in the order of :data:`FEATURES`.

    Margins are taken among the pairs that overlap (IoU > 0), the candidates the motion gate
    leaves, so a similarity's margin says whether it picks one of the detections the track
    could take. Absent appearance gives similarity 0 and margins 0, flagged by
    ``has_appearance``.
    """
    iou = np.asarray(inputs.iou, dtype=np.float64)
    m, n = iou.shape
    app = np.asarray(inputs.appearance_valid, dtype=bool)
    sim = np.where(app, inputs.similarity, 0.0)
    overlapping = iou > 0.0
    candidates = app & overlapping
    motion_t = np.log(np.maximum(np.asarray(inputs.motion_seconds, float), _MIN_SECONDS))
    appear_t = np.log(np.maximum(np.asarray(inputs.appearance_seconds, float), _MIN_SECONDS))
    motion_t = np.broadcast_to(motion_t.reshape(m, 1), (m, n))
    appear_t = np.where(app, appear_t.reshape(m, 1), 0.0)
    columns = [
        iou,
        sim,
        app.astype(float),
        rival_margin(sim, candidates),
        rival_margin(sim.T, candidates.T).T,
        rival_margin(iou, overlapping),
        rival_margin(iou.T, overlapping.T).T,
        motion_t,
        appear_t,
        np.broadcast_to(np.asarray(inputs.score, float).reshape(1, n), (m, n)),
        iou * motion_t,
        sim * appear_t,
        sim * iou,
    ]
    return np.stack(columns, axis=-1)


@dataclass(frozen=True)
class PairScorer:
    """Logistic regression over :func:`pair_features`, with the features standardised.

    Attributes:
        weights: (F,) coefficients of the standardised features.
        bias: intercept.
        mean: (F,) feature means of the training pairs.
        scale: (F,) feature standard deviations of the training pairs (> 0).
        features: the feature names, which must equal :data:`FEATURES`.
        provenance: free text: the data and command that fitted it.
    """

    weights: tuple[float, ...]
    bias: float
    mean: tuple[float, ...]
    scale: tuple[float, ...]
    features: tuple[str, ...] = FEATURES
    provenance: str = ""

    def __post_init__(self) -> None:
        if tuple(self.features) != FEATURES:
            raise PolyceptaError(
                f"pair scorer features {list(self.features)} differ from this version's "
                f"{list(FEATURES)}: refit it with bench/pair_scorer.py"
            )
        for name in ("weights", "mean", "scale"):
            if len(getattr(self, name)) != len(FEATURES):
                raise PolyceptaError(f"pair scorer {name} needs {len(FEATURES)} values")

    def logit(self, features: np.ndarray) -> np.ndarray:
        """(..., F) features -> (...) log-odds that the pair is one person."""
        z = (features - np.asarray(self.mean)) / np.asarray(self.scale)
        return z @ np.asarray(self.weights) + self.bias

    def probability(self, inputs: PairInputs) -> np.ndarray:
        """(m, n) probability that each pair is one person."""
        logit = self.logit(pair_features(inputs))
        return 1.0 / (1.0 + np.exp(-np.clip(logit, -50.0, 50.0)))

    def to_dict(self) -> dict:
        return {
            "features": list(self.features),
            "weights": list(self.weights),
            "bias": self.bias,
            "mean": list(self.mean),
            "scale": list(self.scale),
            "provenance": self.provenance,
        }

    def save(self, path: Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1) + "\n")


def load_pair_scorer(path: str | Path | None = None) -> PairScorer:
    """The scorer in ``path`` (JSON written by :meth:`PairScorer.save`), or the shipped one."""
    where = SHIPPED_SCORER if path is None else Path(path)
    try:
        text = where.read_text()
    except OSError as error:
        raise PolyceptaError(f"pair scorer {where}: {error.strerror}") from None
    try:
        data = json.loads(text)
        return PairScorer(
            weights=tuple(data["weights"]),
            bias=float(data["bias"]),
            mean=tuple(data["mean"]),
            scale=tuple(data["scale"]),
            features=tuple(data["features"]),
            provenance=data.get("provenance", ""),
        )
    except (json.JSONDecodeError, KeyError, TypeError) as error:
        raise PolyceptaError(f"pair scorer {where}: not a scorer file ({error})") from None
