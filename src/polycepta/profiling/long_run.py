"""A long tracking stream for soak runs: synthetic objects that enter through a border, cross
the view and leave, with per-object embeddings, driving ``Tracker.update`` directly; and
the run loop that records live tracks, state-bank size, time and memory per frame.
``bench/bench_long_run.py`` runs 10,000 frames; tests/test_long_run.py a shorter stream."""

from __future__ import annotations

import gc
import time
import tracemalloc
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from polycepta.appearance.model import Polycepta
from polycepta.appearance.states import AppearanceStateBank
from polycepta.embedding.crops import CropConfig
from polycepta.tracking.config import TrackerConfig
from polycepta.tracking.cues import EMBEDDING_DIM, make_cue
from polycepta.tracking.tracker import Tracker

_PAGE_BYTES = 4096  # /proc/self/statm counts pages
# Frames between memory readings: each collects garbage first (arrays that wait for the cyclic
# collector are not held memory) and reads /proc, costing more than a frame.
_MEMORY_EVERY = 50
_MIB = 2**20
DEFAULT_BANK_CAPACITY = 64  # AppearanceStateBank's own default


@dataclass(frozen=True)
class StreamConfig:
    """A stationary stream: objects are born uniformly over time and live a bounded while.

    Attributes:
        frames: T, length of the stream.
        objects_per_frame: mean number of objects born per frame (about 400 over 10,000
            frames); with ``lifetime`` and ``speed`` it sets how many are in view at once.
        lifetime: (min, max) frames an object stays in view.
        width, height: image size in pixels; objects walk across it.
        object_height: (min, max) box height in pixels (width = 0.4 x height, pedestrian-like).
        speed: (min, max) pixels per frame.
        box_noise: detection box jitter, fraction of the box size.
        miss_rate: chance a visible object is not detected in a frame.
        false_positives: mean spurious high-score detections per frame (each starts a tentative
            track that dies the next frame: churn for the life cycle and the state bank).
        embedding_noise: per-frame noise added to an object's unit embedding, per dimension
            relative to 1 / sqrt(d): 1.0 makes noise as large as the signal.
        seed: everything is drawn from it.
    """

    frames: int = 10_000
    objects_per_frame: float = 0.04
    lifetime: tuple[int, int] = (60, 240)
    width: int = 640
    height: int = 480
    object_height: tuple[float, float] = (60.0, 160.0)
    speed: tuple[float, float] = (1.0, 4.0)
    box_noise: float = 0.02
    miss_rate: float = 0.1
    false_positives: float = 0.05
    embedding_noise: float = 0.5
    seed: int = 0


@dataclass
class Stream:
    """Detections of every frame, with the object each came from.

    Attributes (N detections over the stream):
        frame: (N,) int64, 1-based, sorted.
        object_id: (N,) int64, 0-based object, -1 for false positives.
        box: (N, 4) float64 x1, y1, x2, y2.
        score: (N,) float64 in [0, 1].
        embedding: (N, d_f) float32, the object's embedding plus noise (random for FPs).
        starts: (T + 1,) int64, rows of frame f are ``starts[f - 1]:starts[f]``.
        n_objects: K, objects in the stream.
    """

    frame: np.ndarray
    object_id: np.ndarray
    box: np.ndarray
    score: np.ndarray
    embedding: np.ndarray
    starts: np.ndarray
    n_objects: int

    def at(self, frame: int) -> slice:
        return slice(int(self.starts[frame - 1]), int(self.starts[frame]))


def make_stream(config: StreamConfig) -> Stream:
    """Objects entering from the left or right border and walking across (see StreamConfig)."""
    rng = np.random.default_rng(config.seed)
    T, W, H = config.frames, config.width, config.height
    # Births start before frame 1, so that the stream is stationary from its first frame.
    first_birth = 1 - config.lifetime[1]
    n_objects = max(1, rng.poisson(config.objects_per_frame * (T - first_birth + 1)))
    born = rng.integers(first_birth, T + 1, n_objects)
    life = rng.integers(config.lifetime[0], config.lifetime[1] + 1, n_objects)
    height = rng.uniform(*config.object_height, n_objects)
    width = 0.4 * height
    direction = rng.choice([-1.0, 1.0], n_objects)
    speed = rng.uniform(*config.speed, n_objects) * direction
    start_x = np.where(direction > 0, 0.0, W - width)
    top = rng.uniform(0, H - height)

    # One row per (object, frame of its life), cut at the end of the stream.
    object_id = np.repeat(np.arange(n_objects), life)
    age = np.arange(len(object_id)) - np.repeat(np.cumsum(life) - life, life)
    frame = born[object_id] + age
    keep = (frame >= 1) & (frame <= T) & (rng.random(len(frame)) >= config.miss_rate)
    object_id, age, frame = object_id[keep], age[keep], frame[keep]
    x1 = start_x[object_id] + speed[object_id] * age
    y1 = top[object_id] + rng.normal(0, 0.5, len(age))
    w, h = width[object_id], height[object_id]
    box = np.stack([x1, y1, x1 + w, y1 + h], axis=1)
    box += rng.normal(0, config.box_noise, box.shape) * np.stack([w, h, w, h], axis=1)
    inside = (box[:, 2] > 0) & (box[:, 0] < W)
    object_id, frame, box = object_id[inside], frame[inside], box[inside]
    # Objects born before frame 1 that left before it never show: renumber the others 0..K-1.
    shown, object_id = np.unique(object_id, return_inverse=True)
    n_objects = len(shown)
    score = rng.uniform(0.7, 1.0, len(frame))

    n_false = rng.poisson(config.false_positives * T)
    false_frame = rng.integers(1, T + 1, n_false)
    false_h = rng.uniform(*config.object_height, n_false)
    false_xy = rng.uniform(0, 1, (n_false, 2)) * [W, H]
    false_box = np.column_stack([false_xy, false_xy + np.column_stack([0.4 * false_h, false_h])])

    frame = np.concatenate([frame, false_frame])
    object_id = np.concatenate([object_id, np.full(n_false, -1)])
    box = np.concatenate([box, false_box])
    score = np.concatenate([score, rng.uniform(0.7, 1.0, n_false)])
    order = np.argsort(frame, kind="stable")
    frame, object_id, box, score = frame[order], object_id[order], box[order], score[order]

    d = EMBEDDING_DIM
    base = rng.normal(size=(n_objects + 1, d))  # the last row is shared by false positives
    base /= np.linalg.norm(base, axis=1, keepdims=True)
    noise = rng.normal(0, config.embedding_noise / np.sqrt(d), (len(frame), d))
    embedding = (base[object_id] + noise).astype(np.float32)  # object -1 -> row K
    starts = np.searchsorted(frame, np.arange(1, T + 2), side="left")
    return Stream(frame, object_id, box, score, embedding, starts, n_objects)


class StreamEmbedder:
    """The embedder of a stream: a frame's boxes -> their stream embeddings, found by the
    boxes' exact coordinates (set :attr:`frame` before each ``Tracker.update``)."""

    needs_image = False
    dim = EMBEDDING_DIM
    crop = CropConfig()
    fingerprint = "stream-embeddings"

    def __init__(self, stream: Stream):
        self.stream = stream
        self._rows: dict[bytes, int] = {}

    def set_frame(self, frame: int) -> None:
        rows = self.stream.at(frame)
        self._rows = {
            box.tobytes(): i for i, box in enumerate(self.stream.box[rows], start=rows.start)
        }

    def __call__(self, image, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rows = np.fromiter((self._rows[b.tobytes()] for b in boxes), np.int64, len(boxes))
        return self.stream.embedding[rows], np.ones(len(rows), dtype=bool)


def build_tracker(
    cue: str, stream: Stream, bank_capacity: int = DEFAULT_BANK_CAPACITY
) -> tuple[Tracker, StreamEmbedder]:
    """A default tracker with the ``polycepta`` cue (untrained cell, a state bank starting with
    ``bank_capacity`` rows) or the ``reid`` cue."""
    embedder = StreamEmbedder(stream)
    if cue == "polycepta":
        torch.manual_seed(0)
        bank = AppearanceStateBank(Polycepta(), capacity=bank_capacity)
        appearance = make_cue(cue, embedder, bank=bank)
    else:
        appearance = make_cue(cue, embedder)
    return Tracker(TrackerConfig(), appearance, frame_rate=30.0), embedder


def rss_bytes() -> int:
    """Resident set size of this process (Linux), 0 where /proc is not there."""
    statm = Path("/proc/self/statm")
    return int(statm.read_text().split()[1]) * _PAGE_BYTES if statm.exists() else 0


@dataclass
class RunRecord:
    """Per-frame measurements of one run (T frames), preallocated so that recording them does
    not itself allocate while memory is traced.

    Attributes:
        wall_ms, cpu_ms: (T,) time of ``Tracker.update``.
        tracks: (T,) tracks the tracker holds (tentative, tracked, lost).
        bank_rows: (T,) rows of the cue's state table (bank capacity, reid store rows).
        bank_tracks: (T,) tracks the cue holds a state for.
        traced: (T,) tracemalloc current bytes (0 when not tracing), and
        rss: (T,) resident set size in bytes, both read every ``_MEMORY_EVERY`` frames (the
            last reading is repeated in between).
        max_id: highest track id handed out.
        reappeared: ids that were removed and later came back (must stay empty).
        mismatched_frames: frames where the cue held a track the tracker did not, or (polycepta
            bank) missed one it had.
    """

    wall_ms: np.ndarray
    cpu_ms: np.ndarray
    tracks: np.ndarray
    bank_rows: np.ndarray
    bank_tracks: np.ndarray
    traced: np.ndarray
    rss: np.ndarray
    max_id: int = 0
    reappeared: tuple[int, ...] = ()
    mismatched_frames: tuple[int, ...] = ()


def _cue_table(tracker: Tracker) -> tuple[int, np.ndarray]:
    """(rows of the cue's state table, ids it holds) for the polycepta and reid cues."""
    cue = tracker.appearance
    table = getattr(cue, "bank", cue)  # the state bank, or the reid cue's embedding store
    return table.capacity, table.track_ids()


def run_stream(
    cue: str,
    stream: Stream,
    trace_memory: bool = True,
    bank_capacity: int = DEFAULT_BANK_CAPACITY,
) -> RunRecord:
    """Track the whole stream with one cue, checking ids and the cue's table every frame."""
    T = len(stream.starts) - 1
    tracker, embedder = build_tracker(cue, stream, bank_capacity)
    record = RunRecord(*(np.zeros(T) for _ in range(7)))
    # Ids are handed out in increasing order, at most one per detection.
    removed = np.zeros(len(stream.frame) + 2, dtype=bool)
    previous = np.zeros(0, np.int64)
    reappeared, mismatched = [], []
    rss, traced = rss_bytes(), 0
    if trace_memory:
        tracemalloc.start()
    try:
        for frame in range(1, T + 1):
            rows = stream.at(frame)
            dets = np.column_stack([stream.box[rows], stream.score[rows]])
            embedder.set_frame(frame)
            wall, cpu = time.perf_counter(), time.process_time()
            out = tracker.update(dets)
            record.cpu_ms[frame - 1] = (time.process_time() - cpu) * 1e3
            record.wall_ms[frame - 1] = (time.perf_counter() - wall) * 1e3
            ids = tracker.track_ids
            seen = np.concatenate([ids, out[:, 4].astype(np.int64)])
            if removed[seen].any():
                reappeared.extend(np.unique(seen[removed[seen]]).tolist())
            removed[np.setdiff1d(previous, ids)] = True
            previous = ids
            rows_held, held = _cue_table(tracker)
            extra = np.setdiff1d(held, ids).size
            missing = np.setdiff1d(ids, held).size if cue == "polycepta" else 0
            if extra or missing:
                mismatched.append(frame)
            record.tracks[frame - 1] = len(ids)
            record.bank_rows[frame - 1] = rows_held
            record.bank_tracks[frame - 1] = len(held)
            if frame % _MEMORY_EVERY == 0:
                gc.collect()
                traced = tracemalloc.get_traced_memory()[0] if trace_memory else 0
                rss = rss_bytes()
            record.traced[frame - 1], record.rss[frame - 1] = traced, rss
            if len(ids):
                record.max_id = max(record.max_id, int(ids.max()))
    finally:
        if trace_memory:
            tracemalloc.stop()
    record.reappeared = tuple(reappeared)
    record.mismatched_frames = tuple(mismatched)
    return record


def window_summary(record: RunRecord, frames: slice) -> dict[str, float]:
    """Medians over a window of frames (max for table sizes)."""
    return {
        "wall_ms": float(np.median(record.wall_ms[frames])),
        "cpu_ms": float(np.median(record.cpu_ms[frames])),
        "tracks": float(np.mean(record.tracks[frames])),
        "bank_rows": float(np.max(record.bank_rows[frames])),
        "bank_tracks": float(np.mean(record.bank_tracks[frames])),
        "traced_mib": float(np.median(record.traced[frames])) / _MIB,
        "rss_mib": float(np.median(record.rss[frames])) / _MIB,
    }
