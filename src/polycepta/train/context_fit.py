"""Fitting the context-aware memory gate (ours) on the crops a tracker actually sees.

The gate of the agreement alone, fitted on annotated boxes, hardly depends on the crop (0.033
to 0.054): in tracking it is a moving average (docs/results.md, "What the memory is in
tracking"). Here the objects are the public detections that cover an annotated person (one
to one, IoU >= 0.5: :func:`~polycepta.data.sequences.detections_as_objects`), kept where the
tracker would embed them (score above ``high_thresh``), and every appearance carries its
observation's context (:func:`~polycepta.tracking.observation.observation_context`): the
frame's other detections for coverage, the object's previous appearance standing in for the
track's predicted box, and the seconds since that appearance. The gate (agreement and the
context's features, nine numbers) is then fitted over the frozen cell and backbone for
association itself (:func:`~polycepta.train.memory_fit.fit_memory`), with the memory alone as
the estimate: what the tracker reads.

Shapes: L appearances of an object, c = CONTEXT_WIDTH.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch

from polycepta.appearance.cells import with_memory, without_memory
from polycepta.appearance.model import Polycepta
from polycepta.data.sequences import ObjectFilter, ObjectSequence, half_split, object_sequences
from polycepta.embedding.cache import build_cache
from polycepta.embedding.embedder import Embedder
from polycepta.io.mot import load_sequence
from polycepta.structures import PolyceptaError
from polycepta.tracking.config import TrackerConfig
from polycepta.tracking.observation import gate_features, observation_context

Contexts = dict[tuple[str, int], np.ndarray]  # (scene, track id) -> (L, c) gate features


def _context_of(obj: ObjectSequence, det, fps: float, embed_thresh: float) -> np.ndarray:
    """(L, c) gate features of each appearance of ``obj`` (boxes: detections of ``det``)."""
    features = []
    for j, (frame, box) in enumerate(zip(obj.frames, obj.boxes, strict=True)):
        rows = det.rows_at(int(frame))
        boxes, scores = det.box[rows], det.score[rows]
        own = int(np.flatnonzero(np.all(boxes == box, axis=1))[0])
        previous = obj.boxes[max(j - 1, 0)][None]
        seconds = np.array([(frame - obj.frames[max(j - 1, 0)]) / fps])
        ctx = observation_context(boxes, scores, np.array([own]), previous, seconds, embed_thresh)
        features.append(gate_features(ctx, 1)[0])
    return np.array(features, np.float32).reshape(len(obj), -1)


def _confident(obj: ObjectSequence, det, embed_thresh: float) -> ObjectSequence | None:
    """``obj`` reduced to the appearances whose detection scores above ``embed_thresh``."""
    keep = np.zeros(len(obj), dtype=bool)
    for j, (frame, box) in enumerate(zip(obj.frames, obj.boxes, strict=True)):
        rows = det.rows_at(int(frame))
        hit = rows[np.all(det.box[rows] == box, axis=1)]
        keep[j] = len(hit) > 0 and det.score[hit[0]] > embed_thresh
    if keep.sum() < 2:
        return None
    return dataclasses.replace(
        obj, frames=obj.frames[keep], embeddings=obj.embeddings[keep], boxes=obj.boxes[keep]
    )


def detection_objects(
    folders: list[Path],
    embedder: Embedder,
    part: str = "train",
    embed_thresh: float = TrackerConfig.high_thresh,
    object_filter: ObjectFilter | None = None,
    cache_dir: Path | None = None,
) -> tuple[list[ObjectSequence], Contexts]:
    """Detector-crop objects of each sequence's ``part`` ("train": first half, "val": second
    half, "all": every frame) and their appearances' gate features; ``embed_thresh``: the
    tracker's (only detections above it teach a track's appearance)."""
    from polycepta.train.dataset import DataConfig, _object_rows

    objects, contexts = [], {}
    object_filter = object_filter or ObjectFilter()
    config = DataConfig(boxes="det", object_filter=object_filter, cache_dir=cache_dir)
    for folder in folders:
        seq = load_sequence(folder, with_det=True)
        if seq.info.image_dir is None:  # nothing to embed (ADL-Rundle-6 here)
            continue
        cached = build_cache(seq, embedder, cache_dir, include_det=True, progress=False)
        table, cls, consider = _object_rows(seq, cached, config)
        first, second = half_split(seq.info.length)
        frames = {"train": first, "val": second, "all": (1, seq.info.length)}[part]
        for obj in object_sequences(seq.info.name, table, cls, consider, object_filter, frames):
            kept = _confident(obj, seq.det, embed_thresh)
            if kept is not None:
                objects.append(kept)
                contexts[kept.scene, kept.track_id] = _context_of(
                    kept, seq.det, seq.info.frame_rate, embed_thresh
                )
    if not objects:
        raise PolyceptaError("no detector-crop objects found for the context gate")
    return objects, contexts


def context_cell(model: Polycepta) -> Polycepta:
    """A context-gate cell around ``model``'s paper cell, starting as ``model``'s gate of the
    agreement alone (the context's weights 0) with its readout."""
    cell = with_memory(without_memory(model), memory_gate_inputs="context")
    if model.use_memory and not (model.gate_from_state or model.gate_from_context):
        with torch.no_grad():
            cell.memory_gate.weight.zero_()
            cell.memory_gate.weight[0, 0] = model.memory_gate.weight[0, 0]
            cell.memory_gate.bias.copy_(model.memory_gate.bias)
            cell.memory_readout.copy_(model.memory_readout)
    return cell


# A context gate closed on covered crops: the one the training halves chose under the
# association of 2026-12-21 (``bench/gate_search.py --grid --grid-features coverage,in_front``;
# their choice has moved with the tracker's defaults since, docs/results.md). A clean crop
# moves the memory by sigmoid(-3) = 0.047 (a moving average at 0.953), a crop half covered
# from in front by 0.0001.
COVER_GATE = {"bias": -3.0, "agreement": 0.0, "coverage": -6.0, "in_front": -6.0}


def set_gate(cell: Polycepta, name: str, value: float) -> None:
    """Set one number of a context cell's gate: "bias", "agreement" or a GATE_FEATURES name."""
    from polycepta.tracking.observation import GATE_FEATURES

    with torch.no_grad():
        if name == "bias":
            cell.memory_gate.bias.fill_(value)
        else:
            cell.memory_gate.weight[0, ("agreement", *GATE_FEATURES).index(name)] = value


def cover_gate_cell(model: Polycepta, gate: dict[str, float] = COVER_GATE) -> Polycepta:
    """A context cell around ``model``'s paper cell with ``gate``'s numbers (the others 0)."""
    cell = context_cell(model)
    with torch.no_grad():
        cell.memory_gate.weight.zero_()
    for name, value in gate.items():
        set_gate(cell, name, value)
    return cell.eval()


def gate_table(cell: Polycepta) -> dict[str, float]:
    """The fitted gate's weights by input name, and its bias."""
    from polycepta.tracking.observation import GATE_FEATURES

    weights = cell.memory_gate.weight.detach()[0].tolist()
    names = ("agreement", *GATE_FEATURES)
    return {**dict(zip(names, weights, strict=True)), "bias": float(cell.memory_gate.bias.detach())}
