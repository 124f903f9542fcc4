"""A DeepSORT-style appearance gallery: each track keeps its last ``budget`` embeddings.

DeepSORT (Wojke et al., 2017) compares a detection with the nearest of a track's last 100
features: the pair's similarity is the largest cosine between the detection and any member
of the track's gallery, pair by pair (:meth:`Gallery.similarity`), so two detections of one
track may each be compared with a different member.
Shapes: k tracks, b = budget, d features, n detections.
"""

from __future__ import annotations

import numpy as np

from polycepta.vectors import l2_normalise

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

    def similarity(self, rows: np.ndarray, det_emb: np.ndarray) -> np.ndarray:
        """(k, n): per pair, the largest cosine between the detection (n, d) and a member of
        the row's gallery (DeepSORT's nearest-neighbour distance is 1 minus it); 0 for a row
        with no member and for an all-zero detection, as :func:`appearance_similarity`."""
        det = l2_normalise(det_emb, np.float32)  # the members' type: no float64 copy of them
        count = self._count[rows]
        used = int(count.max(initial=0))  # a gallery fills slots 0, 1, ... before it wraps
        if used == 0 or len(det) == 0:
            return np.zeros((len(rows), len(det)))
        cosines = self._members[rows, :used] @ det.T  # (k, used, n)
        held = np.arange(used)[None, :] < count[:, None]  # (k, used)
        best = np.where(held[:, :, None], cosines, -np.inf).max(axis=1)
        return np.where(count[:, None] > 0, best, 0.0).astype(np.float64)
