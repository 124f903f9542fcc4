"""Appearance quality of next-appearance estimates (paper: Quantitative Appearance-State
Evolution; Table I). Pure functions over per-object appearance sequences.

An *estimate table* holds, for every appearance (object o at its j-th frame f), the estimate of
the object's future appearance made right after observing frame f: Polycepta's X_hat_{f+1},
or, for frame-wise ReID, the embedding of frame f itself (or its moving average over the track).
Rows follow the flat order of the objects: object 0's appearances, then object 1's, and so on.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from polycepta.data.sequences import ObjectSequence
from polycepta.vectors import l2_normalise

# BoT-SORT's appearance momentum: smooth = 0.9 smooth + 0.1 feature, on L2-normalised features.
EMA_MOMENTUM = 0.9


def _flat_index(objects: list[ObjectSequence]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(scene id, frame, object) of every appearance in flat order, each (E,)."""
    scenes = {s: i for i, s in enumerate(sorted({o.scene for o in objects}))}
    scene = np.concatenate([np.full(len(o), scenes[o.scene]) for o in objects])
    frame = np.concatenate([o.frames for o in objects])
    obj = np.repeat(np.arange(len(objects)), [len(o) for o in objects])
    return scene, frame, obj


def _frame_groups(objects: list[ObjectSequence]) -> list[np.ndarray]:
    """Flat rows grouped by (scene, frame), in time order within each scene."""
    scene, frame, _ = _flat_index(objects)
    order = np.lexsort((frame, scene))
    keys = scene[order] * (1 << 32) + frame[order]
    return np.split(order, np.flatnonzero(np.diff(keys)) + 1)


def raw_estimates(objects: list[ObjectSequence]) -> np.ndarray:
    """Frame-wise ReID: the estimate is the current embedding, (E, d_f)."""
    return np.concatenate([o.embeddings for o in objects]).astype(np.float32)


def ema_estimates(objects: list[ObjectSequence], momentum: float = EMA_MOMENTUM) -> np.ndarray:
    """The track's exponential moving average of normalised embeddings, as BoT-SORT keeps it."""
    out = []
    for o in objects:  # offline study code; the online tracker keeps EMAs vectorised
        x = l2_normalise(o.embeddings.astype(np.float64))
        smooth = np.empty_like(x)
        smooth[0] = x[0]
        for j in range(1, len(x)):
            smooth[j] = l2_normalise(momentum * smooth[j - 1] + (1 - momentum) * x[j])
        out.append(smooth)
    return np.concatenate(out).astype(np.float32) if out else np.zeros((0, 0), np.float32)


StepFn = Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


def recurrent_estimates(
    step: StepFn, objects: list[ObjectSequence], d_state: int
) -> tuple[np.ndarray, np.ndarray]:
    """Run a recurrent cell over every object as a tracker would: frame by frame, all objects of
    a frame in one batch, each from the zero state at its first appearance.

    Returns (estimates (E, d_f), states (E, d_s)) in flat order.
    """
    flat_x = raw_estimates(objects)
    states = torch.zeros(len(objects), d_state)
    est = np.zeros_like(flat_x)
    h_out = np.zeros((len(flat_x), d_state), np.float32)
    _, _, obj = _flat_index(objects)
    with torch.no_grad():
        for rows in _frame_groups(objects):
            o = torch.from_numpy(obj[rows])
            x_hat, h = step(torch.from_numpy(flat_x[rows]), states[o])
            states[o] = h
            est[rows] = x_hat.numpy()
            h_out[rows] = h.numpy()
    return est, h_out


@dataclass
class GapQuality:
    """Quality of estimates made at frame t for the true appearance at frame t + gap.

    For each pair (object, t) with the object present at both t and t + gap:
        similarity: cosine(estimate_t, X_{t+gap}), (P,)
        margin: similarity minus the best similarity of the same estimate to any other object
            present at both t and t + gap (D1 - D2), (P,); NaN when it is alone
        switched: (P,) bool, appearance-only association gives the true appearance at t + gap
            to another object's estimate (the most similar estimate among the co-present).
        frame: (P,) the frame t; lifetime: (P,) frames since the object's first appearance.
    """

    gap: int
    similarity: np.ndarray
    margin: np.ndarray
    switched: np.ndarray
    frame: np.ndarray
    lifetime: np.ndarray

    @property
    def pairs(self) -> int:
        return len(self.similarity)

    @property
    def switches(self) -> int:
        return int(self.switched.sum())

    @property
    def mean_margin(self) -> float:
        m = self.margin[np.isfinite(self.margin)]
        return float(m.mean()) if len(m) else float("nan")

    @property
    def mean_similarity(self) -> float:
        return float(self.similarity.mean()) if self.pairs else float("nan")

    def summary(self) -> dict:
        """{"similarity", "margin", "switches", "pairs"}: one gap's row of a quality report."""
        return {
            "similarity": self.mean_similarity,
            "margin": self.mean_margin,
            "switches": self.switches,
            "pairs": self.pairs,
        }


def _cat(parts: list[np.ndarray], dtype) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0, dtype)


def gap_quality(
    objects: list[ObjectSequence],
    estimates: np.ndarray,
    gap: int = 1,
    targets: np.ndarray | None = None,
) -> GapQuality:
    """Compare each estimate at frame t with the object's true appearance at frame t + gap.

    ``targets`` (E, d) are the true appearances in the estimates' space; the default is the raw
    embeddings (what Polycepta estimates). A trained ReID model compares its own embeddings.
    """
    _, frame, obj = _flat_index(objects)
    target_rows = {}
    for row, key in enumerate(zip(obj.tolist(), frame.tolist(), strict=True)):
        target_rows[key] = row
    first_frame = np.array([o.frames[0] for o in objects])
    sims, margins, switched, frames, lifetimes = [], [], [], [], []
    est_n = l2_normalise(estimates.astype(np.float64))
    truth = raw_estimates(objects) if targets is None else targets
    emb_n = l2_normalise(truth.astype(np.float64))
    for rows in _frame_groups(objects):
        later = np.array(
            [target_rows.get((o, f + gap), -1) for o, f in zip(obj[rows], frame[rows], strict=True)]
        )
        present = later >= 0
        rows, later = rows[present], later[present]
        if len(rows) == 0:
            continue
        sim = est_n[rows] @ emb_n[later].T  # (k, k): estimates by true later appearances
        diag = np.diag(sim).copy()
        off = sim.copy()
        np.fill_diagonal(off, -np.inf)
        best_other = off.max(axis=1) if len(rows) > 1 else np.full(len(rows), np.nan)
        sims.append(diag)
        margins.append(diag - best_other)
        # Each later appearance (column) goes to its most similar estimate (row).
        switched.append(sim.argmax(axis=0) != np.arange(len(rows)))
        frames.append(frame[rows])
        lifetimes.append(frame[rows] - first_frame[obj[rows]])
    return GapQuality(
        gap=gap,
        similarity=_cat(sims, float),
        margin=_cat(margins, float),
        switched=_cat(switched, bool),
        frame=_cat(frames, np.int64),
        lifetime=_cat(lifetimes, np.int64),
    )


def quality_report(
    objects: list[ObjectSequence],
    estimates: np.ndarray,
    gaps: tuple[int, ...],
    targets: np.ndarray | None = None,
) -> dict:
    """Mean similarity, mean margin, switches and pairs per gap, keyed "gap{k}" (see
    :func:`gap_quality`; estimates (E, d), targets (E, d) or None for the raw embeddings)."""
    return {f"gap{gap}": gap_quality(objects, estimates, gap, targets).summary() for gap in gaps}
