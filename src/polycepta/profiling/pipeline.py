"""The full-system passes of the efficiency table, as ``polycepta track`` runs the pipeline.

Frames are decoded at the tracker's reduction (``read_image(path, reduce)``, boxes scaled by
``frame_scale``), and the embedder is wrapped so that the crops the tracker actually asks for
(high-score detections whose pair motion does not settle, :func:`polycepta.tracking.cost.
clear_by_motion`) are recorded per frame: the feature stage then times exactly those crops,
and decode + features + association add up to the sequential full system.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from polycepta.io.frames import read_ahead, read_image
from polycepta.profiling.timing import time_frames
from polycepta.tracking.tracker import Tracker


@dataclass
class Frames:
    """The processed frames' detections, prepared outside every timed region.

    reduce: frames are decoded this many times smaller on each side (the tracker's default
    for the sequence's height); boxes stay in full-frame pixels.
    """

    numbers: list[int]  # 1-based frames
    dets: list[np.ndarray]  # per frame (n, 6) x1, y1, x2, y2, score, cls
    paths: list[Path]
    reduce: int = 1

    @property
    def scale(self) -> float:
        """Decoded size over full size, the tracker's ``frame_scale``."""
        return 1.0 / self.reduce

    def image(self, i: int) -> np.ndarray:
        """Frame index ``i`` decoded as the tracker decodes it."""
        return read_image(self.paths[i], self.reduce)


class RecordingEmbedder:
    """An embedder that logs the boxes (in decoded-image pixels) it is asked to embed, per
    frame: ``next_frame()`` opens a frame's (0, 4) entry, each call appends to it."""

    def __init__(self, embedder):
        self.embedder = embedder
        self.dim, self.crop, self.fingerprint = embedder.dim, embedder.crop, embedder.fingerprint
        self.boxes: list[np.ndarray] = []

    def next_frame(self) -> None:
        self.boxes.append(np.zeros((0, 4)))

    def __call__(self, image: np.ndarray, boxes: np.ndarray):
        self.boxes[-1] = np.concatenate([self.boxes[-1], np.asarray(boxes, np.float64)])
        return self.embedder(image, boxes)

    def embed_crops(self, batch):
        return self.embedder.embed_crops(batch)


def full_system(frames: Frames, tracker: Tracker, recording: RecordingEmbedder) -> np.ndarray:
    """Decode + ``Tracker.update`` frame after frame (``tracker`` built on ``recording``):
    seconds (F,)."""

    def work(i: int) -> None:
        recording.next_frame()
        tracker.update(frames.dets[i], frames.image(i), frames.scale)

    return time_frames(len(frames.dets), work)


def full_system_read_ahead(frames: Frames, tracker: Tracker) -> np.ndarray:
    """As :func:`full_system`, the next frames decoded in a background thread (what
    ``track_sequence`` does): seconds (F,) from one frame's end to the next's."""
    pairs = read_ahead(range(len(frames.dets)), frames.image)

    def work(i: int) -> None:
        index, image = next(pairs)
        tracker.update(frames.dets[index], image, frames.scale)

    return time_frames(len(frames.dets), work)
