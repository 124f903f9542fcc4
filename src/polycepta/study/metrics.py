"""Summary statistics of the appearance-quality study: start/end percentiles of the
similarity (paper, Table I), similarity-versus-lifetime curves (its figure), and the cosine
between co-present objects (its orthogonality table). Pure functions over arrays and
:class:`~polycepta.data.quality.GapQuality`.

*Lifetime* is the number of frames since the object's first appearance in the evaluated part
of the sequence (a half, under the half-val protocol), so lifetime 0 is the first estimate, made
from the zero state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from polycepta.data.quality import GapQuality, gap_quality
from polycepta.data.sequences import ObjectSequence, flat_offsets
from polycepta.vectors import l2_normalise

# Cosines of co-present pairs are computed this many pairs at a time: bounds the memory of
# the (chunk, d_f) gathers on crowded sequences.
PAIR_CHUNK = 16384


@dataclass(frozen=True)
class Windows:
    """The "start" and "end" of an object's life, over which P50 and P10 are taken.

    start_lifetime: start = pairs with lifetime < this (the state has seen fewer than 10
        appearances: the early, sparsely initialised state the U-gate is meant to protect).
    end_lifetime: end = pairs with lifetime >= this. 100 frames is about 40 % of a 263-frame
        MOT16-09 half (3.3 s at 30 fps, 14 s for PETS09 at 7 fps): long past the cell's fast
        time scales, and still reached by enough objects to give hundreds of pairs.
    long_lived_only: take both windows over the same objects, those whose span in the
        evaluated part (last frame - first frame) is at least ``end_lifetime``, as the paper
        follows objects with a long lifetime. Otherwise "start" mixes every short track (of
        other sequences and crowds) with an "end" made of the few long ones.
    """

    start_lifetime: int = 10
    end_lifetime: int = 100
    long_lived_only: bool = True

    def __post_init__(self) -> None:
        if not 0 < self.start_lifetime <= self.end_lifetime:
            raise ValueError("0 < start_lifetime <= end_lifetime is required")


@dataclass(frozen=True)
class WindowStats:
    """Similarity percentiles over one window's pairs (NaN when it has none)."""

    pairs: int
    p50: float
    p10: float


@dataclass(frozen=True)
class GapMetrics:
    """One method at one gap: the Table I figures, plus counts to judge their support.

    pairs, switches, margin, similarity: over every pair of every evaluated object.
    start, end: P50 / P10 of the similarity in the windows, over ``window_objects`` objects.
    """

    gap: int
    pairs: int
    switches: int
    switch_rate: float
    margin: float
    similarity: float
    window_objects: int
    start: WindowStats
    end: WindowStats


def window_stats(similarity: np.ndarray, keep: np.ndarray) -> WindowStats:
    """P50 and P10 (numpy's linear interpolation) of ``similarity[keep]``; both (P,)."""
    values = similarity[keep]
    if len(values) == 0:
        return WindowStats(0, float("nan"), float("nan"))
    p10, p50 = np.percentile(values, [10, 50])
    return WindowStats(len(values), float(p50), float(p10))


def long_lived(objects: list[ObjectSequence], min_span: int) -> np.ndarray:
    """(n_objects,) bool: the object's last frame is at least ``min_span`` after its first."""
    return np.array([o.frames[-1] - o.frames[0] >= min_span for o in objects], dtype=bool)


def object_rows(objects: list[ObjectSequence], keep: np.ndarray) -> np.ndarray:
    """Flat rows (in quality.py's estimate-table order) of the objects where ``keep``."""
    offsets = flat_offsets(objects)
    parts = [np.arange(a, b) for a, b, k in zip(offsets[:-1], offsets[1:], keep, strict=True) if k]
    return np.concatenate(parts) if parts else np.zeros(0, np.int64)


def empty_quality(gap: int) -> GapQuality:
    """A GapQuality without pairs."""
    none = np.zeros(0)
    return GapQuality(gap, none, none, none.astype(bool), *([none.astype(np.int64)] * 2))


def window_quality(
    objects: list[ObjectSequence],
    estimates: np.ndarray,
    gap: int,
    windows: Windows,
    targets: np.ndarray | None = None,
) -> tuple[GapQuality, int]:
    """The pairs the windows (and the lifetime curve) are taken over, and their object count.

    A pair's similarity depends on its own object only (not on who else is present), so
    restricting to long-lived objects is a row selection of the estimate table.
    estimates, targets: (E, d) in flat order over ``objects``.
    """
    if not windows.long_lived_only:
        return gap_quality(objects, estimates, gap, targets), len(objects)
    keep = long_lived(objects, windows.end_lifetime)
    if not keep.any():  # e.g. 15-frame halves: nobody reaches the end window
        return empty_quality(gap), 0
    rows = object_rows(objects, keep)
    chosen = [o for o, k in zip(objects, keep, strict=True) if k]
    sub_targets = None if targets is None else targets[rows]
    return gap_quality(chosen, estimates[rows], gap, sub_targets), len(chosen)


def summarize_gap(
    overall: GapQuality, windowed: GapQuality, windows: Windows, window_objects: int
) -> GapMetrics:
    """Table I figures from the pairs of all objects and those of the window objects."""
    start = windowed.lifetime < windows.start_lifetime
    end = windowed.lifetime >= windows.end_lifetime
    return GapMetrics(
        gap=overall.gap,
        pairs=overall.pairs,
        switches=overall.switches,
        switch_rate=overall.switches / overall.pairs if overall.pairs else float("nan"),
        margin=overall.mean_margin,
        similarity=overall.mean_similarity,
        window_objects=window_objects,
        start=window_stats(windowed.similarity, start),
        end=window_stats(windowed.similarity, end),
    )


@dataclass(frozen=True)
class LifetimeCurve:
    """Similarity percentiles per lifetime bin, each (B,): bins start at ``lifetime``."""

    lifetime: np.ndarray
    pairs: np.ndarray
    p10: np.ndarray
    p25: np.ndarray
    p50: np.ndarray
    p75: np.ndarray


def lifetime_curve(
    similarity: np.ndarray, lifetime: np.ndarray, bin_width: int, min_pairs: int
) -> LifetimeCurve:
    """Percentiles of ``similarity`` (P,) in bins of ``lifetime`` (P,) ``bin_width`` frames
    wide; bins with fewer than ``min_pairs`` pairs are left out (their percentiles are noise)."""
    if len(similarity) == 0:
        empty = np.zeros(0)
        return LifetimeCurve(empty.astype(np.int64), empty.astype(np.int64), *([empty] * 4))
    bins = lifetime // bin_width
    order = np.argsort(bins, kind="stable")
    keys, starts, counts = np.unique(bins[order], return_index=True, return_counts=True)
    keep = counts >= min_pairs
    groups = [similarity[order[s : s + n]] for s, n in zip(starts[keep], counts[keep], strict=True)]
    q = np.array([np.percentile(g, [10, 25, 50, 75]) for g in groups]).reshape(-1, 4)
    return LifetimeCurve(keys[keep] * bin_width, counts[keep], q[:, 0], q[:, 1], q[:, 2], q[:, 3])


@dataclass(frozen=True)
class CopresentPairs:
    """Every unordered pair of distinct objects present in the same frame of the same scene.

    a, b: (P,) flat rows of the two appearances; lifetime: (P,) frames since both objects
    were first present (0 = the first frame they share).
    """

    a: np.ndarray
    b: np.ndarray
    lifetime: np.ndarray


def copresent_pairs(objects: list[ObjectSequence]) -> CopresentPairs:
    """The co-present pairs of ``objects``, in (scene, frame) order."""
    scene_id = {s: i for i, s in enumerate(sorted({o.scene for o in objects}))}
    lengths = [len(o) for o in objects]
    scene = np.repeat([scene_id[o.scene] for o in objects], lengths).astype(np.int64)
    frame = np.concatenate([o.frames for o in objects]) if objects else np.zeros(0, np.int64)
    obj = np.repeat(np.arange(len(objects)), lengths)
    first = np.array([o.frames[0] for o in objects], dtype=np.int64)
    order = np.lexsort((frame, scene))
    keys = scene[order] * (1 << 32) + frame[order]
    a_parts, b_parts = [], []
    for rows in np.split(order, np.flatnonzero(np.diff(keys)) + 1):  # one frame of one scene
        i, j = np.triu_indices(len(rows), 1)
        a_parts.append(rows[i])
        b_parts.append(rows[j])
    a = np.concatenate(a_parts) if a_parts else np.zeros(0, np.int64)
    b = np.concatenate(b_parts) if b_parts else np.zeros(0, np.int64)
    together = np.maximum(first[obj[a]], first[obj[b]])
    return CopresentPairs(a, b, frame[a] - together)


@dataclass(frozen=True)
class SimilarityStats:
    """Cosine between co-present objects' vectors (paper: orthogonality table).

    at_frame: mean cosine over the pairs in their ``at``-th shared frame (the paper traces
    two pedestrians over 10 frames and reports the 10th); NaN when no pair gets there.
    """

    pairs: int
    mean: float
    std: float
    min: float
    max: float
    at: int
    at_frame: float


def pair_similarity(vectors: np.ndarray, pairs: CopresentPairs, at: int = 10) -> SimilarityStats:
    """Statistics of cos(vectors[a], vectors[b]) over ``pairs``; vectors (E, d)."""
    if len(pairs.a) == 0:
        nan = float("nan")
        return SimilarityStats(0, nan, nan, nan, nan, at, nan)
    v = l2_normalise(vectors)
    cos = np.concatenate(
        [
            np.einsum("pd,pd->p", v[pairs.a[s : s + PAIR_CHUNK]], v[pairs.b[s : s + PAIR_CHUNK]])
            for s in range(0, len(pairs.a), PAIR_CHUNK)
        ]
    )
    at_rows = pairs.lifetime == at - 1
    return SimilarityStats(
        pairs=len(cos),
        mean=float(cos.mean()),
        std=float(cos.std()),
        min=float(cos.min()),
        max=float(cos.max()),
        at=at,
        at_frame=float(cos[at_rows].mean()) if at_rows.any() else float("nan"),
    )
