"""Appearance cues the tracker can fuse with motion: ``none``, ``reid`` and ``polycepta``.

A cue turns a frame's detections into embeddings once per frame (:meth:`observe`), tells the
tracker what each track's appearance is expected to be (:meth:`track_appearance`), and is told
the outcome of association (:meth:`on_matched`, :meth:`on_new`, :meth:`on_removed`), exactly
as the Kalman filter is for motion. Shapes: n detections, m (or k) tracks, d = 576 (d_f).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from polycepta.embedding.backbone import FEATURE_DIM
from polycepta.embedding.embedder import Embedder
from polycepta.structures import PolyceptaError, TrackRows
from polycepta.tracking.config import ReidConfig, parse_cue
from polycepta.vectors import l2_normalise

EMBEDDING_DIM = FEATURE_DIM  # d_f, MobileNetV3-small's pooled feature size
_INITIAL_CAPACITY = 64  # rows of the reid store before it first grows (it doubles)


class AppearanceStateBankLike(Protocol):
    """The part of :class:`polycepta.appearance.states.AppearanceStateBank` the cue uses."""

    def add(self, track_ids: np.ndarray) -> None: ...
    def update(self, track_ids: np.ndarray, embeddings: np.ndarray) -> None: ...
    def predict(
        self, track_ids: np.ndarray, gaps: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]: ...
    def remove(self, track_ids: np.ndarray) -> None: ...
    def reset(self) -> None: ...
    def last_update_gate(self, track_ids: np.ndarray) -> np.ndarray: ...

    def last_memory_gate(self, track_ids: np.ndarray) -> np.ndarray: ...
    def __contains__(self, track_id: int) -> bool: ...
    def holds(self, track_ids: np.ndarray) -> np.ndarray: ...


class AppearanceCue(Protocol):
    """What the tracker asks of an appearance cue."""

    needs_image: bool

    def observe(self, image: np.ndarray | None, det_boxes: np.ndarray):
        """-> det embeddings (n, d) float32, valid (n,) bool."""

    def track_appearance(self, track_ids: np.ndarray, gaps: np.ndarray | None = None):
        """-> expected track embeddings (m, d) float32, exists (m,) bool; ``gaps`` (m,):
        frames since a crop last taught each track's appearance, the age of its estimate (a
        cue may expect a different appearance after a long absence)."""

    def on_matched(self, track_ids: np.ndarray, det_emb: np.ndarray, valid=None) -> None: ...
    def on_new(self, track_ids: np.ndarray, det_emb: np.ndarray, valid=None) -> None: ...
    def on_removed(self, track_ids: np.ndarray) -> None: ...
    def reset(self) -> None: ...

    def diagnostics(self, track_ids: np.ndarray) -> np.ndarray:
        """-> (m, 2) float: per track, the mean update gate U and the memory gate g of its
        last update, NaN where there is none."""


def _ids(track_ids) -> np.ndarray:
    return np.asarray(track_ids, dtype=np.int64).reshape(-1)


def _valid_mask(valid, k: int) -> np.ndarray:
    return np.ones(k, dtype=bool) if valid is None else np.asarray(valid, dtype=bool).reshape(k)


class NoAppearance:
    """Motion only: no embeddings, every detection's appearance is unavailable."""

    needs_image = False

    def observe(self, image, det_boxes):
        n = len(det_boxes)
        return np.zeros((n, 0), np.float32), np.zeros(n, dtype=bool)

    def track_appearance(self, track_ids, gaps=None):
        m = len(track_ids)
        return np.zeros((m, 0), np.float32), np.zeros(m, dtype=bool)

    def on_matched(self, track_ids, det_emb, valid=None) -> None:
        pass

    def on_new(self, track_ids, det_emb, valid=None) -> None:
        pass

    def on_removed(self, track_ids) -> None:
        pass

    def reset(self) -> None:
        pass

    def diagnostics(self, track_ids):
        return np.full((len(track_ids), 2), np.nan)


class _EmbedderCue:
    """Shared part of the cues that embed detection crops."""

    def __init__(self, embedder: Embedder, dim: int = EMBEDDING_DIM):
        self.embedder = embedder
        self.dim = dim

    @property
    def needs_image(self) -> bool:
        # A precomputed embedder (cached embeddings of every detection) needs no pixels.
        return getattr(self.embedder, "needs_image", True)

    def observe(self, image, det_boxes):
        """image (H, W, 3) uint8 RGB, det_boxes (n, 4) -> emb (n, d) float32, valid (n,)."""
        n = len(det_boxes)
        if n == 0:
            return np.zeros((0, self.dim), np.float32), np.zeros(0, dtype=bool)
        if image is None and self.needs_image:
            raise PolyceptaError("this appearance cue needs the frame image; none was given")
        emb, valid = self.embedder(image, np.asarray(det_boxes, dtype=np.float64))
        emb = np.asarray(emb, dtype=np.float32).reshape(n, self.dim)
        return emb, np.asarray(valid, dtype=bool).reshape(n)


class ReidCue(_EmbedderCue):
    """Static ReID-style appearance: a track expects its last (or EMA-smoothed) embedding.

    Embeddings live in one (capacity, d) array whose rows a :class:`TrackRows` hands out;
    rows of removed tracks are reused.
    """

    def __init__(
        self, embedder: Embedder, config: ReidConfig | None = None, dim: int = EMBEDDING_DIM
    ):
        super().__init__(embedder, dim)
        self.config = config or ReidConfig()
        self.reset()

    def reset(self) -> None:
        self._rows = TrackRows(_INITIAL_CAPACITY)
        self._store = np.zeros((_INITIAL_CAPACITY, self.dim), np.float32)
        self._has = np.zeros(_INITIAL_CAPACITY, dtype=bool)

    def _assign(self, track_ids: np.ndarray) -> np.ndarray:
        """Rows for ids, new ones for unknown ids; pads the arrays when the store grew."""
        rows = self._rows.assign(track_ids)
        extra = self._rows.capacity - len(self._store)
        if extra > 0:
            self._store = np.concatenate([self._store, np.zeros((extra, self.dim), np.float32)])
            self._has = np.concatenate([self._has, np.zeros(extra, dtype=bool)])
        return rows

    def track_appearance(self, track_ids, gaps=None):
        rows = self._rows.find(_ids(track_ids))
        known = rows >= 0
        emb = np.zeros((len(rows), self.dim), np.float32)
        emb[known] = self._store[rows[known]]
        exists = np.zeros(len(rows), dtype=bool)
        exists[known] = self._has[rows[known]]
        return emb, exists

    def _write(self, track_ids, det_emb, valid) -> None:
        ids = _ids(track_ids)
        valid = _valid_mask(valid, len(ids))
        rows = self._assign(ids)[valid]
        if len(rows) == 0:
            return
        new = l2_normalise(
            np.asarray(det_emb, dtype=np.float32).reshape(len(ids), -1)[valid], np.float32
        )
        if self.config.mode == "ema":
            momentum = self.config.momentum
            old = self._store[rows]
            blended = l2_normalise(momentum * old + (1.0 - momentum) * new, np.float32)
            new = np.where(self._has[rows, None], blended, new)
        self._store[rows] = new
        self._has[rows] = True

    def on_matched(self, track_ids, det_emb, valid=None) -> None:
        self._write(track_ids, det_emb, valid)

    def on_new(self, track_ids, det_emb, valid=None) -> None:
        self._write(track_ids, det_emb, valid)

    def on_removed(self, track_ids) -> None:
        self._has[self._rows.release(_ids(track_ids))] = False

    def diagnostics(self, track_ids):
        return np.full((len(track_ids), 2), np.nan)

    def __len__(self) -> int:
        return len(self._rows)

    @property
    def capacity(self) -> int:
        """Rows of the embedding store (follows the live tracks: rows are reused)."""
        return len(self._store)

    def track_ids(self) -> np.ndarray:
        """(m,) int64 ids of the tracks held, sorted."""
        return self._rows.ids()


class PolyceptaCue(_EmbedderCue):
    """Polycepta's recursive appearance states: a track expects the state bank's prediction.

    New tracks get a zero state, then one update with their first valid embedding; matched
    tracks are updated; lost tracks keep their state (and last prediction) until removed.
    """

    def __init__(self, embedder: Embedder, bank: AppearanceStateBankLike, dim: int = EMBEDDING_DIM):
        super().__init__(embedder, dim)
        self.bank = bank

    def reset(self) -> None:
        self.bank.reset()

    def track_appearance(self, track_ids, gaps=None):
        ids = _ids(track_ids)
        if len(ids) == 0:
            return np.zeros((0, self.dim), np.float32), np.zeros(0, dtype=bool)
        x_hat, has_prediction = self.bank.predict(ids, gaps)
        return np.asarray(x_hat, np.float32), np.asarray(has_prediction, dtype=bool)

    def _update(self, ids: np.ndarray, det_emb, valid) -> None:
        valid = _valid_mask(valid, len(ids))
        if valid.any():
            emb = np.asarray(det_emb, dtype=np.float32).reshape(len(ids), -1)
            self.bank.update(ids[valid], emb[valid])

    def on_new(self, track_ids, det_emb, valid=None) -> None:
        ids = _ids(track_ids)
        if len(ids):
            self.bank.add(ids)
            self._update(ids, det_emb, valid)

    def on_matched(self, track_ids, det_emb, valid=None) -> None:
        ids = _ids(track_ids)
        missing = ~self.bank.holds(ids)
        if missing.any():
            self.bank.add(ids[missing])
        self._update(ids, det_emb, valid)

    def on_removed(self, track_ids) -> None:
        ids = _ids(track_ids)
        self.bank.remove(ids)  # ids it does not hold are ignored

    def diagnostics(self, track_ids):
        ids = _ids(track_ids)
        gates = np.full((len(ids), 2), np.nan)
        present = self.bank.holds(ids)
        if present.any():
            gates[present, 0] = self.bank.last_update_gate(ids[present])
            gates[present, 1] = self.bank.last_memory_gate(ids[present])
        return gates


def make_cue(
    name: str,
    embedder: Embedder | None = None,
    bank: AppearanceStateBankLike | None = None,
    reid: ReidConfig | None = None,
    dim: int = EMBEDDING_DIM,
) -> AppearanceCue:
    """The cue called ``name`` (any spelling of :func:`~polycepta.tracking.config.parse_cue`).

    ``reid`` and ``polycepta`` need an embedder; ``polycepta`` also needs a state bank.
    """
    name, mode = parse_cue(name)
    if mode is not None:
        reid = ReidConfig(mode=mode, momentum=(reid or ReidConfig()).momentum)
    if name == "none":
        return NoAppearance()
    if embedder is None:
        raise PolyceptaError(f"the {name!r} appearance cue needs an embedder")
    if name == "reid":
        return ReidCue(embedder, reid, dim)
    if bank is None:
        raise PolyceptaError("the 'polycepta' appearance cue needs an appearance-state bank")
    return PolyceptaCue(embedder, bank, dim)
