"""Assembling a tracker and its appearance cue from a few named options.

Entry points (CLI, demo, benchmarks) describe what they want in :class:`AppearanceOptions`;
a :class:`TrackerFactory` loads the backbone, the Polycepta model or the ReID head once,
wires the cue, and makes a tracker per sequence.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from polycepta.appearance.checkpoint import (
    check_model_backbone,
    load_polycepta_with_backbone,
    load_reid,
)
from polycepta.appearance.model import Polycepta
from polycepta.appearance.reading import DEFAULT_READ, READS
from polycepta.appearance.states import AppearanceStateBank
from polycepta.embedding.backbone import backbone_fingerprint, load_backbone, load_trained_blocks
from polycepta.embedding.cache import EmbeddingTable
from polycepta.embedding.crops import CropConfig
from polycepta.embedding.embedder import Embedder, make_embedder
from polycepta.structures import PolyceptaError
from polycepta.tracking.config import ReidConfig, TrackerConfig, parse_cue
from polycepta.tracking.cue_protocol import AppearanceCue
from polycepta.tracking.cues import make_cue
from polycepta.tracking.tracker import Tracker


@dataclass(frozen=True)
class AppearanceOptions:
    """Which appearance cue the tracker fuses with motion.

    cue: any spelling :func:`~polycepta.tracking.config.parse_cue` takes, stored as the cue's
        name (``reid-last`` sets ``reid_mode``). "reid" (the default: frame-wise embeddings
        of the shipped person-ReID backbone, ``reid_mode`` ema or last; a trained head if
        ``reid_model`` names one), "polycepta"
        (the appearance state; the model shipped with the package unless ``model`` names
        one) or "none" (motion only). The default is the cue that measured best on the
        training halves with the shipped backbone (docs/results.md).
    polycepta_read: what a track of a memory cell expects after a gap (``memory`` or
        ``readout``; :data:`polycepta.appearance.reading.READS`).
    reid_momentum: weight of the old feature in the reid cue's moving average
        (:class:`~polycepta.tracking.config.ReidConfig`).
    device: where the backbone runs (``cpu``, ``cuda``, ``auto``: :mod:`polycepta.devices`);
        the appearance state stays on the CPU (a few hundred numbers per track).
    """

    cue: str = "reid"
    model: Path | None = None
    reid_mode: str = "ema"
    reid_model: Path | None = None
    reid_onnx: Path | None = None  # an external ONNX ReID network for the reid cue
    weights: Path | None = None
    backend: str = "auto"
    crop: CropConfig | None = None  # None: the backbone's input size
    threads: int | None = 2
    random_backbone: bool = False  # tests: a randomly initialised backbone
    polycepta_read: str = DEFAULT_READ
    reid_momentum: float = ReidConfig.momentum
    device: str = "cpu"

    def __post_init__(self) -> None:
        ReidConfig(mode=self.reid_mode, momentum=self.reid_momentum)  # refuses bad values
        cue, mode = parse_cue(self.cue)
        object.__setattr__(self, "cue", cue)
        if mode is not None:
            object.__setattr__(self, "reid_mode", mode)
        if self.polycepta_read not in READS:
            raise PolyceptaError(
                f"polycepta_read must be one of {READS}, got {self.polycepta_read!r}"
            )
        if self.reid_onnx is not None and self.cue != "reid":
            raise PolyceptaError("an ONNX ReID model (--reid-onnx) is an embedder for --cue reid")


class HeadEmbedder:
    """An embedder followed by a trained ReID head: (n, 576) -> (n, 576)."""

    def __init__(self, embedder: Embedder, head: torch.nn.Module):
        self.inner, self.head = embedder, head.eval()
        self.dim, self.crop = embedder.dim, embedder.crop
        self.fingerprint = f"{embedder.fingerprint}+reid"
        self.needs_image = getattr(embedder, "needs_image", True)

    def __call__(self, image, boxes):
        emb, valid = self.inner(image, boxes)
        with torch.inference_mode():
            return self.head(torch.from_numpy(emb)).numpy(), valid


class PrecomputedEmbedder:
    """Embeddings of a sequence's detections computed beforehand (the embedding cache):
    boxes are looked up by their frame and exact coordinates, so parameter sweeps never re-run
    the backbone. Only valid for the detections of the sequence the table was built from.

    The frame is part of the key: detectors with integer or grid-aligned boxes (DPM on
    MOT16-09, ACF on the TUD sequences) give the very same box in many frames (4,978 of
    MOT16-09's 5,976 detections share their coordinates with another frame's), each with its
    own crop."""

    needs_image = False
    keyed_by_frame = True  # the cue passes the frame number to :meth:`lookup`

    def __init__(self, table: EmbeddingTable, crop: CropConfig, fingerprint: str):
        self.dim = table.embedding.shape[1]
        self.crop, self.fingerprint = crop, fingerprint
        boxes = np.asarray(table.box, np.float64)
        frames = np.asarray(table.frame, np.int64)
        self._rows = {
            (int(f), b.tobytes()): i for i, (f, b) in enumerate(zip(frames, boxes, strict=True))
        }
        self._table = table

    def lookup(self, frame: int, boxes) -> tuple[np.ndarray, np.ndarray]:
        """frame number, boxes (n, 4) -> their embeddings (n, d) and validity (n,)."""
        boxes = np.asarray(boxes, dtype=np.float64)
        keys = ((int(frame), b.tobytes()) for b in boxes)
        try:
            rows = np.fromiter((self._rows[k] for k in keys), np.int64, len(boxes))
        except KeyError:
            raise PolyceptaError(
                f"a box of frame {frame} is not among the precomputed detections"
            ) from None
        return self._table.embedding[rows], self._table.valid[rows]


@dataclass(frozen=True)
class _Checkpoint:
    """A Polycepta checkpoint, read once: the cell, its metadata, and the backbone tensors
    trained with it (None when the backbone stayed frozen)."""

    model: Polycepta
    meta: dict
    backbone_state: dict | None
    source: str

    @classmethod
    def read(cls, path: Path | None) -> _Checkpoint:
        model, meta, backbone_state = load_polycepta_with_backbone(path)
        return cls(model, meta, backbone_state, str(path or "the default model"))


class TrackerFactory:
    """Everything the appearance options ask for, loaded once; then a tracker per sequence.

    Built once (per command, demo or sweep): the backbone or external embedder, the
    Polycepta checkpoint (read a single time), the ReID head, the cue with its state bank
    (whose step is exported or scripted once) and every fingerprint check. :meth:`tracker`
    makes a fresh :class:`Tracker` for a sequence's frame rate. The trackers share the one
    cue, which each new tracker (and every ``reset``) clears: use one at a time.

    Args:
        config: tracker thresholds and fusion.
        options: which cue, model, weights and runtime.
        embedder: overrides the backbone (e.g. a :class:`PrecomputedEmbedder`).
    """

    def __init__(
        self,
        config: TrackerConfig,
        options: AppearanceOptions,
        embedder: Embedder | None = None,
    ):
        self.config, self.options = config, options
        checkpoint = _Checkpoint.read(options.model) if options.cue == "polycepta" else None
        self.embedder = None
        if options.cue != "none":
            self.embedder = embedder or _load_embedder(options, checkpoint)
        self.cue = _make_cue(options, self.embedder, checkpoint)

    def tracker(self, frame_rate: float = 30.0) -> Tracker:
        """A tracker in its initial state for a sequence of ``frame_rate`` frames/s."""
        return Tracker(self.config, self.cue, frame_rate=frame_rate)


def _load_embedder(options: AppearanceOptions, checkpoint: _Checkpoint | None) -> Embedder:
    """The embedder the cue runs: for a Polycepta model trained together with the backbone
    (``train --finetune-backbone``), the base weights with its trained blocks."""
    if checkpoint is not None and checkpoint.backbone_state is not None:
        return _finetuned_embedder(options, checkpoint)
    if options.reid_onnx is not None:
        from polycepta.embedding.onnx_reid import OnnxReidEmbedder

        return OnnxReidEmbedder(options.reid_onnx, options.threads, options.crop, options.device)
    return make_embedder(
        options.backend,
        options.weights,
        options.crop,
        threads=options.threads,
        random_init=options.random_backbone,
        device=options.device,
    )


def _finetuned_embedder(options: AppearanceOptions, checkpoint: _Checkpoint) -> Embedder:
    backbone = load_backbone(options.weights, random_init=options.random_backbone)
    base, given = checkpoint.meta.get("backbone_fingerprint"), backbone_fingerprint(backbone)
    if base and base != given:
        raise PolyceptaError(
            f"{checkpoint.source} trained its backbone from weights {base[:12]}, but --weights "
            f"gives {given[:12]}: pass the weights it was trained from"
        )
    load_trained_blocks(backbone, checkpoint.backbone_state, checkpoint.source)
    return make_embedder(
        options.backend,
        crop=options.crop,
        threads=options.threads,
        backbone=backbone,
        device=options.device,
    )


def _make_cue(
    options: AppearanceOptions, embedder: Embedder | None, checkpoint: _Checkpoint | None
) -> AppearanceCue:
    if options.cue == "none":
        return make_cue("none")
    if options.cue == "reid":
        if options.reid_model is not None:
            head, meta = load_reid(options.reid_model)
            what = f"the ReID head {options.reid_model}"
            check_model_backbone(meta, embedder.fingerprint, options.random_backbone, what)
            embedder = HeadEmbedder(embedder, head)
        reid = ReidConfig(mode=options.reid_mode, momentum=options.reid_momentum)
        return make_cue("reid", embedder, reid=reid, dim=embedder.dim)
    check_model_backbone(checkpoint.meta, embedder.fingerprint, options.random_backbone)
    bank = AppearanceStateBank(checkpoint.model, read=options.polycepta_read)
    return make_cue("polycepta", embedder, bank=bank)


def build_embedder(options: AppearanceOptions) -> Embedder:
    """The embedder the cue of ``options`` runs (for a cache or a sweep that precomputes
    embeddings); reads the Polycepta checkpoint only when it may carry a trained backbone."""
    checkpoint = _Checkpoint.read(options.model) if options.cue == "polycepta" else None
    return _load_embedder(options, checkpoint)


def build_tracker(
    config: TrackerConfig,
    options: AppearanceOptions,
    frame_rate: float = 30.0,
    embedder: Embedder | None = None,
) -> Tracker:
    """One tracker with the cue ``options`` asks for; ``embedder`` overrides the backbone.
    For several sequences build a :class:`TrackerFactory` once instead."""
    return TrackerFactory(config, options, embedder).tracker(frame_rate)
