"""Embedding tables: the embeddings of a box table's rows, found by ``(frame, track_id)``."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

_KEY_ID_BITS = 32  # (frame, track_id) packed into one int64 as frame << 32 | id


@dataclass
class EmbeddingTable:
    """Embeddings of the rows of one box table, in the table's row order.

    Attributes (N rows):
        frame: (N,) int64; track_id: (N,) int64 (-1 for detections);
        box: (N, 4) float64 x1, y1, x2, y2; visibility: (N,) float64;
        embedding: (N, d_f) float32, 0 where not valid;
        valid: (N,) bool, the box gave a usable crop (see ``crops.box_pixels``).
    """

    frame: np.ndarray
    track_id: np.ndarray
    box: np.ndarray
    visibility: np.ndarray
    embedding: np.ndarray
    valid: np.ndarray
    _sorted_keys: tuple[np.ndarray, np.ndarray] | None = field(
        default=None, repr=False, compare=False
    )

    def __len__(self) -> int:
        return len(self.frame)

    def lookup(self, frames: np.ndarray, track_ids: np.ndarray) -> np.ndarray:
        """Row indices of ``(frame, track_id)`` pairs, (k,) int64, -1 where absent."""
        if self._sorted_keys is None:
            keys = _pack_keys(self.frame, self.track_id)
            order = np.argsort(keys, kind="stable")
            self._sorted_keys = (keys[order], order)
        sorted_keys, order = self._sorted_keys
        query = _pack_keys(np.asarray(frames).reshape(-1), np.asarray(track_ids).reshape(-1))
        if len(sorted_keys) == 0:
            return np.full(len(query), -1, dtype=np.int64)
        pos = np.minimum(np.searchsorted(sorted_keys, query), len(sorted_keys) - 1)
        found = sorted_keys[pos] == query
        return np.where(found, order[pos], -1).astype(np.int64)


@dataclass
class CachedEmbeddings:
    """The cached embeddings of one sequence; a source is ``None`` when not requested/present."""

    path: Path
    gt: EmbeddingTable | None
    det: EmbeddingTable | None
    meta: dict


def _pack_keys(frame: np.ndarray, track_id: np.ndarray) -> np.ndarray:
    low = track_id.astype(np.int64) & ((1 << _KEY_ID_BITS) - 1)
    return (frame.astype(np.int64) << _KEY_ID_BITS) | low
