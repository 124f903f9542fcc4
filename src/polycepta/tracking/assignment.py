"""Thresholded linear assignment of tracks to detections (ByteTrack's ``linear_assignment``)."""

from __future__ import annotations

import numpy as np

try:
    import lap
except ImportError:  # pragma: no cover - lap is a declared dependency
    lap = None


def _empty_matches() -> np.ndarray:
    return np.zeros((0, 2), dtype=np.int64)


def _solve_extended(cost: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """scipy version of ``lap.lapjv(extend_cost=True, cost_limit=threshold)``: same extension.

    Every row and column may instead go to a dummy at cost threshold / 2, so a pair costing
    more than ``threshold`` is never worth taking (lap's construction).
    """
    from scipy.optimize import linear_sum_assignment

    m, n = cost.shape
    extended = np.full((m + n, n + m), threshold / 2.0)
    extended[m:, n:] = 0.0
    extended[:m, :n] = cost
    rows, cols = linear_sum_assignment(extended)
    row_to_col = np.full(m, -1, dtype=np.int64)
    real = (rows < m) & (cols < n)
    row_to_col[rows[real]] = cols[real]
    col_to_row = np.full(n, -1, dtype=np.int64)
    col_to_row[cols[real]] = rows[real]
    return row_to_col, col_to_row


def linear_assignment(
    cost: np.ndarray, threshold: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-cost matching that leaves a pair unmatched rather than pay more than threshold.

    Args:
        cost: (m, n) tracks by detections; +inf or NaN marks a forbidden pair.
        threshold: finite cost limit; pairs above it are never matched.

    Returns:
        matches (k, 2) int64 rows ``[track_index, det_index]`` (sorted by track index),
        unmatched_tracks (m - k,) int64, unmatched_dets (n - k,) int64.
    """
    cost = np.asarray(cost, dtype=np.float64)
    m, n = cost.shape
    if m == 0 or n == 0:
        return _empty_matches(), np.arange(m, dtype=np.int64), np.arange(n, dtype=np.int64)
    if not np.isfinite(threshold):
        raise ValueError(f"threshold must be finite, got {threshold}")
    # Any value above the threshold is never chosen, so forbidden pairs only need to be above
    # it; finite values keep both solvers' arithmetic well defined.
    above = threshold + 1.0
    cost = np.where(np.isfinite(cost), np.minimum(cost, above), above)
    if lap is not None:
        _, row_to_col, col_to_row = lap.lapjv(cost, extend_cost=True, cost_limit=threshold)
        row_to_col = np.asarray(row_to_col, dtype=np.int64)
        col_to_row = np.asarray(col_to_row, dtype=np.int64)
    else:  # pragma: no cover - exercised in tests by calling _solve_extended directly
        row_to_col, col_to_row = _solve_extended(cost, threshold)
    matched_rows = np.flatnonzero(row_to_col >= 0)
    matches = np.stack([matched_rows, row_to_col[matched_rows]], axis=1)
    return matches, np.flatnonzero(row_to_col < 0), np.flatnonzero(col_to_row < 0)
