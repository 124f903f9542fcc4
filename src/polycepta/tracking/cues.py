"""Appearance cues the tracker can fuse with motion: ``none``, ``reid`` and ``polycepta``.

A cue turns a frame's detections into embeddings once per frame (:meth:`observe`), tells the
tracker what each track's appearance is expected to be (:meth:`track_appearance`) and how
alike each track and detection are (:meth:`similarity`, the cosine with that expectation
unless the cue compares pair by pair, as a gallery does), and is told
the outcome of association (:meth:`on_matched`, :meth:`on_new`, :meth:`on_removed`), exactly
as the Kalman filter is for motion. The updates may be given the observations' context
(:class:`~polycepta.tracking.observation.ObservationContext`: score, coverage, ...).

The ``reid`` cue's modes are the hand-made baselines Polycepta's learned update must beat:
the last embedding, a fixed moving average (BoT-SORT, StrongSORT: momentum 0.9), Deep
OC-SORT's score-adaptive average and a DeepSORT-style gallery of the last embeddings.
What a cue must offer: :mod:`polycepta.tracking.cue_protocol`.
Shapes: n detections, m (or k) tracks, d = 576 (d_f).
"""

from __future__ import annotations

import warnings

import numpy as np

from polycepta.appearance.equivalence import moving_average_equivalent
from polycepta.embedding.backbone import FEATURE_DIM
from polycepta.embedding.embedder import Embedder
from polycepta.structures import PolyceptaError, TrackRows
from polycepta.tracking.config import ReidConfig, parse_cue
from polycepta.tracking.cost import appearance_similarity
from polycepta.tracking.cue_protocol import (
    CONTEXT_FIELDS,
    GATE_COLUMNS,
    AppearanceCue,
    AppearanceStateBankLike,
)
from polycepta.tracking.gallery import Gallery
from polycepta.tracking.observation import ObservationContext, gate_features
from polycepta.vectors import l2_normalise

EMBEDDING_DIM = FEATURE_DIM  # d_f, MobileNetV3-small's pooled feature size
_INITIAL_CAPACITY = 64  # rows of the reid store before it first grows (it doubles)


def expected_similarity(cue: AppearanceCue, track_ids, det_emb, gaps=None):
    """(m, n) cosine between each track's expected embedding and each detection (n, d), and
    whether the track has one (m,): the similarity of every cue with one expectation."""
    track_emb, exists = cue.track_appearance(track_ids, gaps)
    return appearance_similarity(track_emb, det_emb), exists


def _no_diagnostics(track_ids) -> np.ndarray:
    return np.full((len(track_ids), GATE_COLUMNS + len(CONTEXT_FIELDS)), np.nan)


def _ids(track_ids) -> np.ndarray:
    return np.asarray(track_ids, dtype=np.int64).reshape(-1)


def _valid_mask(valid, k: int) -> np.ndarray:
    return np.ones(k, dtype=bool) if valid is None else np.asarray(valid, dtype=bool).reshape(k)


class NoAppearance:
    """Motion only: no embeddings, every detection's appearance is unavailable."""

    needs_image = False
    reads_context = False
    recognises = False

    def observe(self, image, det_boxes, frame_index=None):
        n = len(det_boxes)
        return np.zeros((n, 0), np.float32), np.zeros(n, dtype=bool)

    def track_appearance(self, track_ids, gaps=None):
        m = len(track_ids)
        return np.zeros((m, 0), np.float32), np.zeros(m, dtype=bool)

    similarity = expected_similarity

    def on_matched(self, track_ids, det_emb, valid=None, *, context=None) -> None:
        pass

    def on_new(self, track_ids, det_emb, valid=None, *, context=None) -> None:
        pass

    def on_removed(self, track_ids) -> None:
        pass

    def reset(self) -> None:
        pass

    def diagnostics(self, track_ids):
        return _no_diagnostics(track_ids)


class _EmbedderCue:
    """Shared part of the cues that embed detection crops."""

    reads_context = False
    recognises = True

    def __init__(self, embedder: Embedder, dim: int = EMBEDDING_DIM):
        self.embedder = embedder
        self.dim = dim

    @property
    def needs_image(self) -> bool:
        # A precomputed embedder (cached embeddings of every detection) needs no pixels.
        return getattr(self.embedder, "needs_image", True)

    def observe(self, image, det_boxes, frame_index=None):
        """image (H, W, 3) uint8 RGB, det_boxes (n, 4) -> emb (n, d) float32, valid (n,);
        an embedder that looks embeddings up by frame (``keyed_by_frame``) is given
        ``frame_index`` instead of the image."""
        n = len(det_boxes)
        if n == 0:
            return np.zeros((0, self.dim), np.float32), np.zeros(0, dtype=bool)
        if image is None and self.needs_image:
            raise PolyceptaError("this appearance cue needs the frame image; none was given")
        boxes = np.asarray(det_boxes, dtype=np.float64)
        if getattr(self.embedder, "keyed_by_frame", False):
            emb, valid = self.embedder.lookup(frame_index, boxes)
        else:
            emb, valid = self.embedder(image, boxes)
        emb = np.asarray(emb, dtype=np.float32).reshape(n, self.dim)
        return emb, np.asarray(valid, dtype=bool).reshape(n)

    similarity = expected_similarity


class ReidCue(_EmbedderCue):
    """Static ReID-style appearance: a track expects its last embedding or a moving average
    of them, or (``gallery``) is as alike a detection as the nearest of its last embeddings.

    Embeddings live in one (capacity, d) array whose rows a :class:`TrackRows` hands out;
    rows of removed tracks are reused. ``adaptive`` is Deep OC-SORT's dynamic appearance:
    ``f <- a f + (1 - a) x`` with ``a = m + (1 - m) (1 - trust)``, trust the detection's score
    rescaled to [0, 1] above the embedding threshold (m = ``momentum``; Deep OC-SORT: 0.95),
    so a doubtful detection barely moves the feature; without a context trust is 1.
    """

    def __init__(
        self, embedder: Embedder, config: ReidConfig | None = None, dim: int = EMBEDDING_DIM
    ):
        super().__init__(embedder, dim)
        self.config = config or ReidConfig()
        self.reset()

    @property
    def reads_context(self) -> bool:
        return self.config.mode == "adaptive"  # the others weigh every crop alike

    def reset(self) -> None:
        self._rows = TrackRows(_INITIAL_CAPACITY)
        self._store = np.zeros((_INITIAL_CAPACITY, self.dim), np.float32)
        self._has = np.zeros(_INITIAL_CAPACITY, dtype=bool)
        self._gallery = Gallery(self.dim) if self.config.mode == "gallery" else None

    def _assign(self, track_ids: np.ndarray) -> np.ndarray:
        """Rows for ids, new ones for unknown ids; pads the arrays when the store grew."""
        rows = self._rows.assign(track_ids)
        extra = self._rows.capacity - len(self._store)
        if extra > 0:
            self._store = np.concatenate([self._store, np.zeros((extra, self.dim), np.float32)])
            self._has = np.concatenate([self._has, np.zeros(extra, dtype=bool)])
        if self._gallery is not None:
            self._gallery.fit(self._rows.capacity)
        return rows

    def track_appearance(self, track_ids, gaps=None):
        rows = self._rows.find(_ids(track_ids))
        known = rows >= 0
        emb = np.zeros((len(rows), self.dim), np.float32)
        exists = np.zeros(len(rows), dtype=bool)
        exists[known] = self._has[rows[known]]
        emb[known] = self._store[rows[known]]  # the gallery's latest member in its mode
        return emb, exists

    def similarity(self, track_ids, det_emb, gaps=None):
        """(m, n), (m,): with a gallery, DeepSORT's per-pair nearest member
        (:meth:`Gallery.similarity`); otherwise the cosine with the expected embedding."""
        if self._gallery is None:
            return expected_similarity(self, track_ids, det_emb, gaps)
        rows = self._rows.find(_ids(track_ids))
        known = rows >= 0
        sim = np.zeros((len(rows), len(det_emb)))
        sim[known] = self._gallery.similarity(rows[known], det_emb)
        exists = np.zeros(len(rows), dtype=bool)
        exists[known] = self._has[rows[known]]
        return sim, exists

    def _momentum(self, valid: np.ndarray, context: ObservationContext | None) -> np.ndarray:
        """(k',) weight of the old feature for the valid observations."""
        m = self.config.momentum
        if self.config.mode != "adaptive" or context is None:
            return np.full(int(valid.sum()), m)
        return m + (1.0 - m) * (1.0 - context.trust[valid])

    def _write(self, track_ids, det_emb, valid, context) -> None:
        ids = _ids(track_ids)
        valid = _valid_mask(valid, len(ids))
        rows = self._assign(ids)[valid]
        if len(rows) == 0:
            return
        new = l2_normalise(
            np.asarray(det_emb, dtype=np.float32).reshape(len(ids), -1)[valid], np.float32
        )
        if self._gallery is not None:
            self._gallery.append(rows, new, fresh=~self._has[rows])
        elif self.config.mode in ("ema", "adaptive"):
            momentum = self._momentum(valid, context).astype(np.float32)[:, None]
            old = self._store[rows]
            blended = l2_normalise(momentum * old + (1.0 - momentum) * new, np.float32)
            new = np.where(self._has[rows, None], blended, new)
        self._store[rows] = new
        self._has[rows] = True

    def on_matched(self, track_ids, det_emb, valid=None, *, context=None) -> None:
        self._write(track_ids, det_emb, valid, context)

    def on_new(self, track_ids, det_emb, valid=None, *, context=None) -> None:
        self._write(track_ids, det_emb, valid, context)

    def on_removed(self, track_ids) -> None:
        self._has[self._rows.release(_ids(track_ids))] = False

    def diagnostics(self, track_ids):
        return _no_diagnostics(track_ids)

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
    tracks are updated (with the features of their observations' context, which a context
    gate reads); lost tracks keep their state (and last prediction) until removed.
    """

    reads_context = True  # its gate may read it; its diagnostics report it

    def __init__(self, embedder: Embedder, bank: AppearanceStateBankLike, dim: int = EMBEDDING_DIM):
        super().__init__(embedder, dim)
        self.bank = bank
        self._context: dict[int, np.ndarray] = {}  # the context of each track's last update
        self.equivalent_momentum = moving_average_equivalent(bank)
        if self.equivalent_momentum is not None:
            warnings.warn(
                "--cue polycepta: this model's memory gate hardly depends on the crop, so the "
                f"cue is a moving average at momentum {self.equivalent_momentum:.2f}, as "
                f"--cue reid --reid-momentum {self.equivalent_momentum:.2f} (docs/results.md)",
                stacklevel=2,
            )

    def reset(self) -> None:
        self.bank.reset()
        self._context = {}

    def track_appearance(self, track_ids, gaps=None):
        ids = _ids(track_ids)
        if len(ids) == 0:
            return np.zeros((0, self.dim), np.float32), np.zeros(0, dtype=bool)
        x_hat, has_prediction = self.bank.predict(ids, gaps)
        return np.asarray(x_hat, np.float32), np.asarray(has_prediction, dtype=bool)

    def _update(self, ids: np.ndarray, det_emb, valid, context) -> None:
        valid = _valid_mask(valid, len(ids))
        if not valid.any():
            return
        emb = np.asarray(det_emb, dtype=np.float32).reshape(len(ids), -1)
        context = None if context is None else context.subset(valid)
        if getattr(self.bank, "reads_context", False):
            features = gate_features(context, int(valid.sum()))
            self.bank.update(ids[valid], emb[valid], context=features)
        else:  # a gate of the agreement alone (or the paper's cell): the context is not read
            self.bank.update(ids[valid], emb[valid])
        if context is not None:
            columns = np.column_stack([getattr(context, f) for f in CONTEXT_FIELDS])
            self._context.update(zip(ids[valid].tolist(), columns, strict=True))

    def on_new(self, track_ids, det_emb, valid=None, *, context=None) -> None:
        ids = _ids(track_ids)
        if len(ids):
            self.bank.add(ids)
            self._update(ids, det_emb, valid, context)

    def on_matched(self, track_ids, det_emb, valid=None, *, context=None) -> None:
        ids = _ids(track_ids)
        missing = ~self.bank.holds(ids)
        if missing.any():
            self.bank.add(ids[missing])
        self._update(ids, det_emb, valid, context)

    def on_removed(self, track_ids) -> None:
        ids = _ids(track_ids)
        self.bank.remove(ids)  # ids it does not hold are ignored
        for i in ids.tolist():
            self._context.pop(i, None)

    def diagnostics(self, track_ids):
        ids = _ids(track_ids)
        out = _no_diagnostics(ids)
        present = self.bank.holds(ids)
        if present.any():
            out[present, 0] = self.bank.last_update_gate(ids[present])
            out[present, 1] = self.bank.last_memory_gate(ids[present])
            out[present, 2] = self.bank.last_agreement(ids[present])
        for row, i in enumerate(ids.tolist()):
            if i in self._context:
                out[row, GATE_COLUMNS:] = self._context[i]
        return out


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
