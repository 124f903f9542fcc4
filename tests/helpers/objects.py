"""Synthetic per-object appearance sequences for training tests (no images needed)."""

from __future__ import annotations

import numpy as np

from polycepta.data.sequences import ObjectSequence


def fake_objects(n_objects=24, length=30, d=576, seed=0, scenes=3, noise=0.3):
    """Objects with a private mean appearance plus per-frame noise, spread over a few scenes."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_objects):
        base = rng.random(d).astype(np.float32)
        start = int(rng.integers(1, 10))
        frames = np.arange(start, start + length)
        emb = np.abs(base + noise * rng.normal(size=(length, d))).astype(np.float32)
        out.append(ObjectSequence(f"scene{i % scenes}", i + 1, frames, emb))
    return out
