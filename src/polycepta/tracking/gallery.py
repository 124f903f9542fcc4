"""A DeepSORT-style appearance gallery: each track keeps its last ``budget`` embeddings.

DeepSORT (Wojke et al., 2017) compares a detection with the nearest of a track's last 100
features. The tracker's fusion takes one expected embedding per track, so the gallery gives
each track the member nearest to any of the frame's detections: for a track's best detection
that is DeepSORT's nearest distance, and the track's other pairs see the same member (a
detection it resembles less is compared with that member, not with its own nearest).
Shapes: k tracks, b = budget, d features, n detections.
"""

from __future__ import annotations

import numpy as np

DEEPSORT_BUDGET = 100  # DeepSORT's nn_budget


class Gallery:
    """Ring buffers of unit embeddings, one per row of the caller's track store."""

    def __init__(self, dim: int, budget: int = DEEPSORT_BUDGET, capacity: int = 0):
        if budget < 1:
            raise ValueError(f"the gallery budget must be at least 1, got {budget}")
        self.dim, self.budget = dim, budget
        self._members = np.zeros((capacity, budget, dim), np.float32)  # (rows, b, d)
        self._count = np.zeros(capacity, np.int64)  # members held per row
        self._next = np.zeros(capacity, np.int64)  # slot the next member goes to

    def fit(self, capacity: int) -> None:
        """Grow to ``capacity`` rows (the caller's store grew)."""
        extra = capacity - len(self._count)
        if extra > 0:
            self._members = np.concatenate(
                [self._members, np.zeros((extra, self.budget, self.dim), np.float32)]
            )
            self._count = np.concatenate([self._count, np.zeros(extra, np.int64)])
            self._next = np.concatenate([self._next, np.zeros(extra, np.int64)])

    def append(self, rows: np.ndarray, emb: np.ndarray, fresh: np.ndarray) -> None:
        """Add one unit embedding (k, d) to each row (k,) (unique); ``fresh`` (k,) rows start
        an empty gallery (a new track in a recycled row)."""
        self._count[rows[fresh]] = 0
        self._next[rows[fresh]] = 0
        self._members[rows, self._next[rows]] = emb
        self._next[rows] = (self._next[rows] + 1) % self.budget
        self._count[rows] = np.minimum(self._count[rows] + 1, self.budget)

    def latest(self, rows: np.ndarray) -> np.ndarray:
        """(k, d) the last member added to each row."""
        return self._members[rows, (self._next[rows] - 1) % self.budget]

    def nearest(self, rows: np.ndarray, det_emb: np.ndarray) -> np.ndarray:
        """(k, d): per row, the member most similar to any of the detections (n, d) (unit
        rows); the latest member when there are no detections."""
        if len(rows) == 0 or len(det_emb) == 0:
            return self.latest(rows)
        members = self._members[rows]  # (k, b, d)
        norms = np.linalg.norm(det_emb, axis=1, keepdims=True)
        det = det_emb / np.maximum(norms, 1e-12)
        best = (members @ det.T).max(axis=2)  # (k, b)
        held = np.arange(self.budget)[None, :] < self._count[rows, None]
        best = np.where(held, best, -np.inf)
        return members[np.arange(len(rows)), best.argmax(axis=1)]
