"""Assembling a tracker and its appearance cue from a few named options.

Entry points (CLI, demo, benchmarks) describe what they want in :class:`AppearanceOptions`;
this module loads the backbone, the Polycepta model or the ReID head, and wires the cue.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from polycepta.appearance.checkpoint import load_polycepta_with_backbone, load_reid
from polycepta.appearance.states import AppearanceStateBank
from polycepta.embedding.backbone import backbone_fingerprint, load_backbone, load_trained_blocks
from polycepta.embedding.cache import EmbeddingTable
from polycepta.embedding.crops import CropConfig
from polycepta.embedding.embedder import Embedder, make_embedder
from polycepta.structures import PolyceptaError
from polycepta.tracking.config import ReidConfig, TrackerConfig
from polycepta.tracking.cues import make_cue
from polycepta.tracking.tracker import Tracker


@dataclass(frozen=True)
class AppearanceOptions:
    """Which appearance cue the tracker fuses with motion.

    cue: "reid" (the default: frame-wise embeddings of the shipped person-ReID backbone,
        ``reid_mode`` ema or last; a trained head if ``reid_model`` names one), "polycepta"
        (the appearance state; the model shipped with the package unless ``model`` names
        one) or "none" (motion only). The default is the cue that measured best on the
        training halves with the shipped backbone (docs/results.md).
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

    def __post_init__(self) -> None:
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
    boxes are looked up by their exact coordinates, so parameter sweeps never re-run the
    backbone. Only valid for the detections of the sequence the table was built from."""

    needs_image = False

    def __init__(self, table: EmbeddingTable, crop: CropConfig, fingerprint: str):
        self.dim = table.embedding.shape[1]
        self.crop, self.fingerprint = crop, fingerprint
        self._rows = {box.tobytes(): i for i, box in enumerate(np.asarray(table.box, np.float64))}
        self._table = table

    def __call__(self, image, boxes):
        boxes = np.asarray(boxes, dtype=np.float64)
        try:
            rows = np.fromiter((self._rows[b.tobytes()] for b in boxes), np.int64, len(boxes))
        except KeyError:
            raise PolyceptaError("a box is not among the precomputed detections") from None
        return self._table.embedding[rows], self._table.valid[rows]


def build_embedder(options: AppearanceOptions) -> Embedder:
    """The embedder the cue of ``options`` runs: for a Polycepta model trained together with
    the backbone (``train --finetune-backbone``), the base weights with its trained blocks."""
    if options.cue == "polycepta":
        _, meta, backbone_state = load_polycepta_with_backbone(options.model)
        if backbone_state is not None:
            return _finetuned_embedder(options, meta, backbone_state)
    if options.reid_onnx is not None:
        from polycepta.embedding.onnx_reid import OnnxReidEmbedder

        return OnnxReidEmbedder(options.reid_onnx, options.threads, options.crop)
    return make_embedder(
        options.backend,
        options.weights,
        options.crop,
        threads=options.threads,
        random_init=options.random_backbone,
    )


def _finetuned_embedder(options: AppearanceOptions, meta: dict, state: dict) -> Embedder:
    source = str(options.model or "the default model")
    backbone = load_backbone(options.weights, random_init=options.random_backbone)
    base, given = meta.get("backbone_fingerprint"), backbone_fingerprint(backbone)
    if base and base != given:
        raise PolyceptaError(
            f"{source} trained its backbone from weights {base[:12]}, but --weights gives "
            f"{given[:12]}: pass the weights it was trained from"
        )
    load_trained_blocks(backbone, state, source)
    return make_embedder(
        options.backend, crop=options.crop, threads=options.threads, backbone=backbone
    )


def build_tracker(
    config: TrackerConfig,
    options: AppearanceOptions,
    frame_rate: float = 30.0,
    embedder: Embedder | None = None,
) -> Tracker:
    """A tracker with the cue ``options`` asks for; ``embedder`` overrides the backbone."""
    if options.cue == "none":
        return Tracker(config, make_cue("none"), frame_rate=frame_rate)
    embedder = embedder or build_embedder(options)
    if options.cue == "reid":
        if options.reid_model is not None:
            head, _ = load_reid(options.reid_model)
            embedder = HeadEmbedder(embedder, head)
        cue = make_cue("reid", embedder, reid=ReidConfig(mode=options.reid_mode), dim=embedder.dim)
    elif options.cue == "polycepta":
        model, meta, _ = load_polycepta_with_backbone(options.model)
        expected = meta.get("finetuned_fingerprint") or meta.get("backbone_fingerprint")
        if expected and expected != embedder.fingerprint and not options.random_backbone:
            raise PolyceptaError(
                f"the Polycepta model was trained on backbone weights {expected[:12]}, but the "
                f"embedder uses {embedder.fingerprint[:12]}: pass the matching --weights"
            )
        cue = make_cue("polycepta", embedder, bank=AppearanceStateBank(model))
    else:
        raise PolyceptaError(f"unknown cue {options.cue!r}: polycepta, reid or none")
    return Tracker(config, cue, frame_rate=frame_rate)
