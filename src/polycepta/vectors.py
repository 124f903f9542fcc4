"""The one L2 normaliser of embeddings (tracking costs, the reid cue, ReID scores, the study)."""

from __future__ import annotations

import numpy as np

NORM_EPS = 1e-12  # below this norm a vector has no direction: it normalises to zero


def l2_normalise(x: np.ndarray, dtype: np.dtype | type | None = np.float64) -> np.ndarray:
    """Unit vectors along the last axis: (..., d) -> (..., d) of ``dtype`` (None: keep x's).

    The arithmetic runs in ``dtype``, so float32 callers get float32 results bit for bit as
    ``x / max(|x|, eps)`` computed in float32. Vectors of norm <= NORM_EPS become zero.
    """
    x = np.asarray(x, dtype=dtype)
    norm = np.linalg.norm(x, axis=-1, keepdims=True)
    return np.where(norm > NORM_EPS, x / np.maximum(norm, NORM_EPS), 0.0).astype(
        x.dtype, copy=False
    )
