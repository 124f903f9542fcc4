"""Timing one stage: one pass over the frames, each frame timed on its own."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def time_frames(
    n_frames: int, work: Callable[[int], object], prepare: Callable[[int], object] | None = None
) -> np.ndarray:
    """Seconds (n_frames,) of ``work(i)`` on each frame index i; ``prepare(i)`` runs untimed
    just before it.

    Each stage gets a pass of its own rather than taking turns with the others frame by frame:
    the runtimes' thread pools in one process slow each other down when interleaved
    (onnxruntime keeps its threads spinning after a run; a torch backbone call measured 26 ms
    alone and 70 ms right after an onnxruntime call, 2 threads each). The warm-up frames at the
    start of every pass absorb the hand-over.
    """
    seconds = np.zeros(n_frames)
    for i in range(n_frames):
        if prepare is not None:
            prepare(i)
        start = time.perf_counter()
        work(i)
        seconds[i] = time.perf_counter() - start
    return seconds
