"""What the tracker asks of an appearance cue (:class:`AppearanceCue`) and of the state bank
behind the ``polycepta`` cue (:class:`AppearanceStateBankLike`), and the columns of a cue's
diagnostics. The cues themselves are in :mod:`polycepta.tracking.cues`.
Shapes: n detections, m (or k) tracks, d features.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from polycepta.tracking.observation import ObservationContext


class AppearanceStateBankLike(Protocol):
    """The part of :class:`polycepta.appearance.states.AppearanceStateBank` the cue uses."""

    def add(self, track_ids: np.ndarray) -> None: ...
    def update(
        self, track_ids: np.ndarray, embeddings: np.ndarray, context: np.ndarray | None = None
    ) -> None: ...
    def predict(
        self, track_ids: np.ndarray, gaps: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]: ...
    def remove(self, track_ids: np.ndarray) -> None: ...
    def reset(self) -> None: ...
    def last_update_gate(self, track_ids: np.ndarray) -> np.ndarray: ...

    def last_memory_gate(self, track_ids: np.ndarray) -> np.ndarray: ...
    def last_agreement(self, track_ids: np.ndarray) -> np.ndarray: ...
    def __contains__(self, track_id: int) -> bool: ...
    def holds(self, track_ids: np.ndarray) -> np.ndarray: ...


class AppearanceCue(Protocol):
    """What the tracker asks of an appearance cue."""

    needs_image: bool
    # Whether its updates read the observations' context: the tracker computes the context
    # (k x n overlaps per frame) only for a cue that does.
    reads_context: bool
    # Whether it can tell a track again by its look (every cue but motion only): the tracker
    # then keeps lost tracks for TrackerConfig.appearance_buffer_seconds.
    recognises: bool

    def observe(self, image: np.ndarray | None, det_boxes: np.ndarray, frame_index=None):
        """-> det embeddings (n, d) float32, valid (n,) bool; ``frame_index``: the
        sequence's frame number, which an embedder that looks embeddings up needs."""

    def track_appearance(self, track_ids: np.ndarray, gaps: np.ndarray | None = None):
        """-> expected track embeddings (m, d) float32, exists (m,) bool; ``gaps`` (m,):
        frames since a crop last taught each track's appearance, the age of its estimate (a
        cue may expect a different appearance after a long absence)."""

    def similarity(self, track_ids: np.ndarray, det_emb: np.ndarray, gaps=None):
        """-> (m, n) similarity M_p of each track to each detection (n, d), exists (m,)."""

    def on_matched(self, track_ids: np.ndarray, det_emb: np.ndarray, valid=None, *,
                   context: ObservationContext | None = None) -> None: ...  # fmt: skip
    def on_new(self, track_ids: np.ndarray, det_emb: np.ndarray, valid=None, *,
               context: ObservationContext | None = None) -> None: ...  # fmt: skip
    def on_removed(self, track_ids: np.ndarray) -> None: ...
    def reset(self) -> None: ...

    def diagnostics(self, track_ids: np.ndarray) -> np.ndarray:
        """-> (m, GATE_COLUMNS + len(CONTEXT_FIELDS)) float: per track, the mean update gate
        U, the memory gate g and the agreement cos(X_t, M_{t-1}) it read at its last update,
        then the context that update was given, NaN where there is none."""


# A cue's diagnostics: the two gates and the agreement, then the context columns.
GATE_COLUMNS = 3
CONTEXT_FIELDS = (
    "score", "coverage", "in_front", "height_ratio", "aspect_ratio", "motion_iou",
    "seconds_since_update",
)  # fmt: skip
