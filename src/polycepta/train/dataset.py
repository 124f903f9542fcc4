"""From sequence folders to training and validation objects, through the embedding cache."""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from polycepta.data.sequences import (
    ObjectFilter,
    ObjectSequence,
    detections_as_objects,
    half_split,
    object_sequences,
)
from polycepta.embedding.cache import build_cache
from polycepta.embedding.embedder import Embedder
from polycepta.io.mot import find_sequences, load_sequence
from polycepta.structures import PolyceptaError

SPLITS = ("half", "none")


@dataclass(frozen=True)
class DataConfig:
    """Which objects train and validate.

    split: "half" trains on the first half of every sequence's frames and validates on the
        second (the common half-val protocol); "none" trains on all frames, no validation.
    boxes: "gt" embeds the annotated boxes; "det" the public detections that cover an
        annotated object (IoU >= 0.5, one to one), labelled with its identity: the crops a
        tracker's appearance cue actually sees.
    """

    split: str = "half"
    boxes: str = "gt"
    object_filter: ObjectFilter = field(default_factory=ObjectFilter)
    cache_dir: Path | None = None

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise PolyceptaError(f"unknown split {self.split!r}; choose one of {SPLITS}")
        if self.boxes not in ("gt", "det"):
            raise PolyceptaError(f"boxes must be 'gt' or 'det', got {self.boxes!r}")


@dataclass
class TrainingData:
    """train / validation: the MOT objects; market: Market-1501 tracklets (ours), extra
    training objects, never validation (``add_market_tracklets``)."""

    train: list[ObjectSequence]
    validation: list[ObjectSequence]
    sequences: list[dict]  # provenance: name, path, frames of each part, objects
    market: list[ObjectSequence] = field(default_factory=list)


def add_market_tracklets(
    data: TrainingData, folder: Path, embedder: Embedder, config, cache_dir=None, progress=True
) -> TrainingData:
    """``data`` with the tracklets of a Market-style folder
    (:func:`polycepta.data.market_tracklets.load_market_tracklets`, ``config`` its
    TrackletConfig) as ``market``."""
    from polycepta.data.market_tracklets import load_market_tracklets

    market = load_market_tracklets(folder, embedder, config, cache_dir, progress)
    return dataclasses.replace(data, market=market)


def sequence_folders(paths: list[str | Path]) -> list[Path]:
    """Every sequence folder under the given sequence folders or dataset roots, deduplicated."""
    out: list[Path] = []
    for p in paths:
        for folder in find_sequences(p):
            if folder.resolve() not in {o.resolve() for o in out}:
                out.append(folder)
    return out


def _object_rows(seq, cached, config: DataConfig):
    """The embedding table objects are cut from, with its rows' classes and consider flags."""
    gt = seq.gt
    if config.boxes == "gt":
        return cached.gt, gt.cls, gt.score
    keep = cached.gt.valid & (cached.gt.visibility >= config.object_filter.min_visibility)
    table, rows = detections_as_objects(cached.gt, cached.det, keep)
    return table, gt.cls[rows], gt.score[rows]


def load_training_data(
    paths: list[str | Path], embedder: Embedder, config: DataConfig, progress: bool = True
) -> TrainingData:
    """Embed (once, cached) the ground-truth boxes of every sequence and cut them into objects."""
    train, val, provenance = [], [], []
    for folder in sequence_folders(paths):
        seq = load_sequence(folder, with_det=False)
        if seq.info.image_dir is None:
            warnings.warn(f"{folder}: no image folder, skipped for training", stacklevel=2)
            continue
        with_det = config.boxes == "det"
        if with_det:
            seq = load_sequence(folder, with_det=True)
        cached = build_cache(
            seq, embedder, config.cache_dir, include_det=with_det, progress=progress
        )
        table, cls, consider = _object_rows(seq, cached, config)
        if config.split == "half":
            first, second = half_split(seq.info.length)
        else:
            first, second = (1, seq.info.length), None
        parts = {"train": first, "validation": second}
        record = {"name": seq.info.name, "path": str(folder), "length": seq.info.length}
        for part, frames in parts.items():
            if frames is None:
                continue
            objs = object_sequences(
                seq.info.name, table, cls, consider, config.object_filter, frames
            )
            (train if part == "train" else val).extend(objs)
            record[part] = {"frames": list(frames), "objects": len(objs)}
        provenance.append(record)
    if not train:
        raise PolyceptaError(
            "no training objects found: check the sequences' gt/gt.txt, --classes and "
            "--min-visibility"
        )
    return TrainingData(train, val, provenance)
