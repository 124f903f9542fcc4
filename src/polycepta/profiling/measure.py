"""The paper's efficiency table (Table "Computational throughput"), measured on a real sequence.

:func:`measure_throughput` runs the pipeline's stages over the same frames of one sequence, each
timed on its own with :func:`time.perf_counter` around exactly that stage, on a fixed number of
CPU threads (torch, onnxruntime and OpenCV):

* image decoding: :func:`polycepta.io.frames.read_image` of each frame (JPEG read + decode);
* feature extraction: ``crop_batch`` + backbone on the frame's detections, for torch eager
  (NCHW), torch channels_last and onnxruntime (BatchNorm folded, as the tracker runs them);
  images are decoded outside the timed region;
* Polycepta state evolution: the state-bank operations (predict, update, add, remove) the
  tracker made on each frame, replayed on a fresh bank; and the bare step
  ``(x (k, 576), h (k, 24)) -> (x_hat, h)`` on the same per-frame batches, eager and TorchScript;
* object association: ``Tracker.update`` with the Polycepta cue but embeddings precomputed; the
  state-bank time inside it is measured too, so the fusion + assignment part is reported alone;
  and the motion-only tracker (no appearance cue);
* the full system: decode + crops + backbone + states + fusion + assignment, per frame, with
  onnxruntime and with torch (channels_last) as the backbone runtime.

Every stage and variant gets its own pass over the frames (see :func:`_time_frames` for why they
do not take turns). The first ``warmup_frames`` frames of every pass are run but not timed
(first calls allocate, create oneDNN primitives and let TorchScript profile). Rates are frames
(or crops) divided by the summed per-frame seconds.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import platform
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch

from polycepta.appearance.checkpoint import DEFAULT_MODEL, load_polycepta
from polycepta.appearance.export import script_step
from polycepta.appearance.model import Polycepta
from polycepta.appearance.states import AppearanceStateBank
from polycepta.embedding.backbone import backbone_fingerprint, load_backbone
from polycepta.embedding.cache import EmbeddingTable
from polycepta.embedding.crops import DEFAULT_CROP, CropConfig, crop_batch
from polycepta.embedding.embedder import (
    TorchEmbedder,
    cached_onnx_embedder,
    onnxruntime_available,
)
from polycepta.io.frames import read_image
from polycepta.structures import PolyceptaError, Sequence
from polycepta.tracking.build import PrecomputedEmbedder
from polycepta.tracking.config import TrackerConfig
from polycepta.tracking.cues import make_cue
from polycepta.tracking.tracker import Tracker

ENV_DATA = "POLYCEPTA_DATA"
DEFAULT_SEQUENCE = Path("MOT16") / "train" / "MOT16-09"
_REPO = Path(__file__).resolve().parents[3]  # src/polycepta/eval/throughput.py -> repo root

# Paper, Table "Computational throughput" (Hz): an RTX 3080 Laptop GPU with an AMD Ryzen 9, the
# authors' pipeline (Polycepta inside RobMOT).
PAPER_HZ = {
    "features": 124.78,
    "states": 377.16,
    "association": 2713.25,
    "full": 90.57,
}
PAPER_SETUP = "RTX 3080 laptop GPU, their pipeline"
PAPER_LABELS = {
    "features": "Feature Extraction (MobileNetV3-Small)",
    "states": "Polycepta (Inference & State Evolution)",
    "association": "Object Association",
    "full": "Full System Total",
}
# The tracking issue's targets (frames/s): the motion-only tracker on MOT16-09 public detections,
# and the full system on 2 cores.
TARGET_HZ = {"motion": 1000.0, "full": 30.0}

BACKENDS = ("auto", "torch", "onnx")
# Every stage measured, in pipeline order: key -> (what was timed, the paper's row or None).
STAGES = {
    "decode": ("Image decoding (JPEG read)", None),
    "features/torch-eager": ("Feature extraction, torch eager (crop_batch + backbone)", "features"),
    "features/torch-channels-last": (
        "Feature extraction, torch channels_last (crop_batch + backbone)",
        "features",
    ),
    "features/onnxruntime": ("Feature extraction, onnxruntime (crop_batch + backbone)", "features"),
    "states/bank-eager": (
        "Polycepta state bank, TorchScript step (predict + update + bookkeeping)",
        "states",
    ),
    "states/step-eager": ("Polycepta step (x, h) -> (x_hat, h), eager", "states"),
    "states/step-torchscript": ("Polycepta step (x, h) -> (x_hat, h), TorchScript", "states"),
    "association/tracker": (
        "Association: Tracker.update, Polycepta cue, embeddings precomputed",
        "association",
    ),
    "association/fusion-assignment": (
        "Association without the state-bank time (fusion + assignment + Kalman)",
        "association",
    ),
    "association/motion-only": ("Motion-only tracker (no appearance cue)", None),
    "full/onnxruntime": (
        "Full system, onnxruntime (decode + crops + backbone + states + association)",
        "full",
    ),
    "full/torch-channels-last": (
        "Full system, torch channels_last (decode + crops + backbone + states + association)",
        "full",
    ),
}
PERCENTILE_HIGH = 95  # tail latency reported next to the median


@dataclass(frozen=True)
class ThroughputConfig:
    """What to measure and how.

    Attributes:
        max_frames: process frames 1..max_frames (None: the whole sequence); the first
            ``warmup_frames`` of them are not timed.
        warmup_frames: untimed frames at the start of every stage (first calls are slow).
        threads: intra-op threads of torch, onnxruntime and OpenCV (the tracking issue's 2 cores).
        backend: "auto" measures torch eager, torch channels_last and onnxruntime (full system
            with onnxruntime and torch); "torch" or "onnx" measures only that runtime.
        weights: backbone file; None: the shipped backbone (see ``load_backbone``).
        random_backbone: random backbone weights instead of a file (same cost, no meaning).
        model: Polycepta checkpoint; None: the shipped default model, or an untrained
            (identity-initialised) ``Polycepta()`` when the package ships none.
        tracker: tracker settings of the association and full-system stages.
        crop: crop size of the backbone input.
        onnx_cache_dir: where the ONNX export of the backbone is kept (None: the user cache).
    """

    max_frames: int | None = None
    warmup_frames: int = 10
    threads: int = 2
    backend: str = "auto"
    weights: Path | None = None
    random_backbone: bool = False
    model: Path | None = None
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    crop: CropConfig = DEFAULT_CROP
    onnx_cache_dir: Path | None = None

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise PolyceptaError(f"backend must be one of {', '.join(BACKENDS)}: {self.backend!r}")
        if self.threads < 1:
            raise PolyceptaError(f"threads must be >= 1, got {self.threads}")
        if self.warmup_frames < 0:
            raise PolyceptaError(f"warmup_frames must be >= 0, got {self.warmup_frames}")
        if self.max_frames is not None and self.max_frames < 1:
            raise PolyceptaError(f"max_frames must be >= 1, got {self.max_frames}")


@dataclass(frozen=True)
class StageRate:
    """One timed stage.

    Attributes:
        key: stable identifier, e.g. "features/onnxruntime".
        label: what was timed, for tables.
        component: the paper's row it corresponds to (a key of :data:`PAPER_HZ`), or None.
        frames: timed frames.
        seconds: summed seconds of the timed frames.
        items: crops through the backbone (feature extraction) or tracks stepped (states),
            else None; ``item_name`` says which.
        median_ms, p95_ms: per-frame latency.
    """

    key: str
    label: str
    component: str | None
    frames: int
    seconds: float
    median_ms: float
    p95_ms: float
    items: int | None = None
    item_name: str | None = None

    @property
    def hz(self) -> float:
        """Frames per second."""
        return self.frames / self.seconds

    @property
    def items_per_s(self) -> float | None:
        return None if self.items is None else self.items / self.seconds

    @classmethod
    def from_times(
        cls,
        key: str,
        label: str,
        component: str | None,
        seconds: np.ndarray,
        items: int | None = None,
        item_name: str | None = None,
    ) -> StageRate:
        """seconds: (F,) per timed frame."""
        seconds = np.asarray(seconds, dtype=np.float64)
        return cls(
            key=key,
            label=label,
            component=component,
            frames=len(seconds),
            seconds=float(seconds.sum()),
            median_ms=float(np.median(seconds) * 1e3),
            p95_ms=float(np.percentile(seconds, PERCENTILE_HIGH) * 1e3),
            items=items,
            item_name=item_name,
        )

    def to_dict(self) -> dict:
        out = asdict(self)
        out["hz"] = self.hz
        out["items_per_s"] = self.items_per_s
        if self.component is not None:
            out["paper_hz"] = PAPER_HZ[self.component]
            out["ratio_to_paper"] = self.hz / PAPER_HZ[self.component]
        return out


@dataclass
class ThroughputReport:
    """Everything :func:`measure_throughput` found.

    Attributes:
        sequence: sequence name; frames: timed frames; warmup_frames: untimed ones before them.
        threads: CPU threads used; image_size: (width, height).
        mean_detections: detections per timed frame (after the score rule).
        mean_embedded: high-score detections per timed frame (the ones the tracker embeds).
        mean_state_updates: tracks whose appearance state was stepped, per timed frame.
        model: which Polycepta model ran; weights: which backbone weights.
        stages: the timed stages, in pipeline order.
        machine: CPU, versions, date, load average before and after.
    """

    sequence: str
    frames: int
    warmup_frames: int
    threads: int
    image_size: tuple[int, int]
    mean_detections: float
    mean_embedded: float
    mean_state_updates: float
    model: str
    weights: str
    stages: list[StageRate]
    machine: dict

    def stage(self, key: str) -> StageRate:
        for stage in self.stages:
            if stage.key == key:
                return stage
        raise KeyError(key)

    def to_dict(self) -> dict:
        out = asdict(self)
        out["stages"] = [s.to_dict() for s in self.stages]
        out["paper_hz"] = dict(PAPER_HZ)
        out["paper_setup"] = PAPER_SETUP
        out["targets_hz"] = dict(TARGET_HZ)
        return out


# --------------------------------------------------------------------------- defaults


def data_root() -> Path:
    """``$POLYCEPTA_DATA``, else ``<repo>/../shared/data``."""
    return Path(os.environ.get(ENV_DATA) or _REPO.parent / "shared" / "data")


def default_sequence_dir() -> Path:
    """MOT16-09 (train) below :func:`data_root`."""
    return data_root() / DEFAULT_SEQUENCE


def resolve_model(path: Path | None) -> tuple[Polycepta, str, dict]:
    """The Polycepta cell to run, a description of it, and its checkpoint metadata."""
    if path is not None:
        model, meta = load_polycepta(path)
        return model, f"checkpoint {path}", meta
    if DEFAULT_MODEL.is_file():
        model, meta = load_polycepta(None)
        return model, f"shipped default model {DEFAULT_MODEL.name}", meta
    return (
        Polycepta().eval(),
        "untrained Polycepta() (identity-initialised; no --model given and no shipped default)",
        {},
    )


# --------------------------------------------------------------------------- machine


def machine_info() -> dict:
    """CPU model, visible cores, library versions and the date (UTC)."""
    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    try:
        import onnxruntime

        ort_version = onnxruntime.__version__
    except ImportError:
        ort_version = None
    return {
        "cpu": cpu,
        "cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "logical_cpus": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "torch": torch.__version__,
        "onnxruntime": ort_version,
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
    }


def load_average() -> list[float] | None:
    """1, 5 and 15 minute load averages (None where the OS has none)."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


@contextlib.contextmanager
def thread_limits(threads: int) -> Iterator[None]:
    """torch and OpenCV on ``threads`` threads inside the block (process-wide settings, so
    they are restored afterwards); onnxruntime sessions get theirs when created."""
    torch_before, cv2_before = torch.get_num_threads(), cv2.getNumThreads()
    torch.set_num_threads(threads)
    cv2.setNumThreads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(torch_before)
        cv2.setNumThreads(cv2_before)


# --------------------------------------------------------------------------- state-bank recording


class RecordingBank:
    """An :class:`AppearanceStateBank` that logs the operations of each frame and the seconds
    spent inside them, so that they can be replayed and subtracted from the tracker's time."""

    def __init__(self, bank: AppearanceStateBank):
        self.bank = bank
        self.frames: list[list[tuple[str, tuple]]] = []
        self.seconds: list[float] = []

    def next_frame(self) -> None:
        self.frames.append([])
        self.seconds.append(0.0)

    def _call(self, name: str, *args):
        start = time.perf_counter()
        result = getattr(self.bank, name)(*args)
        self.seconds[-1] += time.perf_counter() - start
        self.frames[-1].append(
            (name, tuple(None if a is None else np.array(a, copy=True) for a in args))
        )
        return result

    def add(self, track_ids):
        return self._call("add", track_ids)

    def update(self, track_ids, embeddings):
        return self._call("update", track_ids, embeddings)

    def predict(self, track_ids, gaps=None):
        return self._call("predict", track_ids, gaps)

    def remove(self, track_ids):
        return self._call("remove", track_ids)

    def reset(self) -> None:
        self.bank.reset()

    def last_update_gate(self, track_ids):
        return self.bank.last_update_gate(track_ids)

    def last_memory_gate(self, track_ids):
        return self.bank.last_memory_gate(track_ids)

    def __contains__(self, track_id) -> bool:
        return track_id in self.bank

    def holds(self, track_ids):
        return self.bank.holds(track_ids)


# --------------------------------------------------------------------------- measurement


@dataclass
class _Frames:
    """The processed frames' detections, prepared outside every timed region."""

    numbers: list[int]  # 1-based frames
    dets: list[np.ndarray]  # per frame (n, 6) x1, y1, x2, y2, score, cls
    paths: list[Path]


def _prepare_frames(sequence: Sequence, max_frames: int | None) -> _Frames:
    info, det = sequence.info, sequence.det
    if det is None:
        raise PolyceptaError(f"sequence {info.name} has no detections to benchmark with")
    if info.image_dir is None:
        raise PolyceptaError(f"sequence {info.name} has no image folder: frames cannot be read")
    last = info.length if max_frames is None else min(max_frames, info.length)
    numbers = list(range(1, last + 1))
    dets = []
    for frame in numbers:
        rows = det.rows_at(frame)
        dets.append(np.column_stack([det.box[rows], det.score[rows], det.cls[rows]]))
    return _Frames(numbers, dets, [info.image_path(f) for f in numbers])


def _time_frames(
    n_frames: int, work: Callable[[int], object], prepare: Callable[[int], object] | None = None
) -> np.ndarray:
    """Seconds (n_frames,) of ``work(i)`` on each frame index i; ``prepare(i)`` runs untimed
    just before it.

    Each stage gets a pass of its own rather than taking turns with the others frame by frame:
    the runtimes' thread pools in one process slow each other down when interleaved
    (onnxruntime keeps its threads spinning after a run; a torch backbone call measured 26 ms
    alone and 70 ms right after an onnxruntime call, 2 threads each). The warm-up frames at the
    start of every pass absorb the hand-over.
    """
    seconds = np.zeros(n_frames)
    for i in range(n_frames):
        if prepare is not None:
            prepare(i)
        start = time.perf_counter()
        work(i)
        seconds[i] = time.perf_counter() - start
    return seconds


def _embedders(config: ThroughputConfig, weights: Path | None) -> tuple[dict, str]:
    """{label: embedder} of the measured runtimes, and the backbone fingerprint."""
    backbone = load_backbone(weights, random_init=config.random_backbone)
    out = {}
    if config.backend in ("auto", "torch"):
        out["torch eager"] = TorchEmbedder(backbone, config.crop, channels_last=False)
        out["torch channels_last"] = TorchEmbedder(backbone, config.crop, channels_last=True)
    if config.backend == "onnx" and not onnxruntime_available():
        raise PolyceptaError("backend 'onnx' needs onnxruntime: pip install 'polycepta[onnx]'")
    if config.backend == "onnx" or (config.backend == "auto" and onnxruntime_available()):
        out["onnxruntime"] = cached_onnx_embedder(
            backbone, config.crop, config.threads, config.onnx_cache_dir
        )
    return out, backbone_fingerprint(backbone)


def _embed(embedder, image: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """crop_batch + backbone, as the embedders do: -> (n, d_f) float32, valid (n,)."""
    batch, valid = crop_batch(
        image, boxes, embedder.crop, channels_last=getattr(embedder, "channels_last", False)
    )
    emb = np.zeros((len(valid), embedder.dim), np.float32)
    if valid.any():
        emb[valid] = embedder.embed_crops(batch if valid.all() else batch[torch.from_numpy(valid)])
    return emb, valid


def _slug(label: str) -> str:
    return label.replace(" ", "-").replace("_", "-")


def _decode_and_features(frames: _Frames, embedders: dict):
    """Decoding alone, then each runtime's crop_batch + backbone on frames decoded untimed.

    Returns ({"decode" or runtime label: seconds (F,)}, embeddings (n, d_f) per frame of the
    last runtime, valid (n,) per frame).
    """
    n = len(frames.dets)
    seconds = {"decode": _time_frames(n, lambda i: read_image(frames.paths[i]))}
    image: list[np.ndarray] = []  # the current frame, decoded by ``prepare``
    embeddings: list[np.ndarray | None] = [None] * n
    valids: list[np.ndarray | None] = [None] * n

    def decode(i: int) -> None:
        image[:] = [read_image(frames.paths[i])]

    for label, embedder in embedders.items():

        def work(i: int, embedder=embedder) -> None:
            embeddings[i], valids[i] = _embed(embedder, image[0], frames.dets[i][:, :4])

        seconds[label] = _time_frames(n, work, prepare=decode)
    return seconds, embeddings, valids


def _embedding_table(frames: _Frames, embeddings, valids) -> EmbeddingTable:
    counts = [len(d) for d in frames.dets]
    n = sum(counts)
    return EmbeddingTable(
        frame=np.repeat(np.array(frames.numbers, np.int64), counts),
        track_id=np.full(n, -1, np.int64),
        box=np.concatenate([d[:, :4] for d in frames.dets]),
        visibility=np.ones(n),
        embedding=np.concatenate(embeddings),
        valid=np.concatenate(valids),
    )


def _associate(frames: _Frames, config: TrackerConfig, frame_rate: float, cue, recording):
    """The Polycepta-cue tracker (embeddings precomputed, bank recorded), then the motion-only
    tracker. Returns {"tracker", "motion": seconds (F,)}."""
    n = len(frames.dets)
    with_cue = Tracker(config, cue, frame_rate=frame_rate)
    motion = Tracker(config, frame_rate=frame_rate)
    return {
        "tracker": _time_frames(
            n, lambda i: with_cue.update(frames.dets[i]), prepare=lambda i: recording.next_frame()
        ),
        "motion": _time_frames(n, lambda i: motion.update(frames.dets[i])),
    }


def _state_pairs(bank: AppearanceStateBank, ops: list[tuple[str, tuple]]) -> list[tuple]:
    """(x (k, d_f), h (k, d_s)) of each update among ``ops``, h the bank's states before the
    frame (zero for a track added in it); each track is updated at most once per frame."""
    pairs = []
    for name, args in ops:
        if name != "update":
            continue
        ids, emb = args
        held = np.array([int(i) in bank for i in ids], dtype=bool)
        h = np.zeros((len(ids), bank.model.config.state_width), np.float32)
        if held.any():
            h[held] = bank.states(ids[held])
        pairs.append((torch.from_numpy(np.ascontiguousarray(emb, np.float32)), torch.from_numpy(h)))
    return pairs


def _evolve_states(model: Polycepta, recording: RecordingBank) -> dict[str, np.ndarray]:
    """The recorded bank operations replayed on a fresh bank; then the bare step on the same
    (x, h) of every update, eager and TorchScript. -> {name: seconds (F,)}."""
    bank = AppearanceStateBank(model)
    n = len(recording.frames)
    pairs: list[list[tuple]] = [[] for _ in range(n)]

    def prepare(i: int) -> None:
        pairs[i] = _state_pairs(bank, recording.frames[i])

    def replay(i: int) -> None:
        for name, args in recording.frames[i]:
            getattr(bank, name)(*args)

    seconds = {"bank-eager": _time_frames(n, replay, prepare=prepare)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit's notice
        scripted = torch.jit.freeze(script_step(model))
    for name, step in (("step-eager", model.step), ("step-torchscript", scripted)):

        def work(i: int, step=step) -> None:
            with torch.inference_mode():
                for x, h in pairs[i]:
                    step(x, h)

        seconds[name] = _time_frames(n, work)
    return seconds


def _full_system(frames: _Frames, trackers: dict[str, Tracker]) -> dict[str, np.ndarray]:
    """Decode + Tracker.update with a real embedder, one pass per runtime."""
    seconds = {}
    for label, tracker in trackers.items():

        def work(i: int, tracker=tracker) -> None:
            tracker.update(frames.dets[i], read_image(frames.paths[i]))

        seconds[label] = _time_frames(len(frames.dets), work)
    return seconds


def _high_count(dets: np.ndarray, high_thresh: float) -> int:
    """Detections (n, 6) the tracker embeds: usable boxes scoring above ``high_thresh``."""
    usable = (dets[:, 2] > dets[:, 0]) & (dets[:, 3] > dets[:, 1])
    return int((usable & (dets[:, 4] > high_thresh)).sum())


def _check_fingerprint(meta: dict, fingerprint: str, random_backbone: bool) -> None:
    expected = meta.get("backbone_fingerprint")
    if expected and expected != fingerprint and not random_backbone:
        raise PolyceptaError(
            f"the Polycepta model was trained on backbone weights {expected[:12]}, but the "
            f"benchmark loads {fingerprint[:12]}: pass the matching --weights"
        )


def measure_throughput(
    sequence: Sequence, config: ThroughputConfig | None = None
) -> ThroughputReport:
    """Time every stage of the pipeline over the first frames of ``sequence``.

    One pass over the same frames per stage and variant, each from frame 1 (trackers need the
    whole history); the first ``warmup_frames`` frames of every pass are run and dropped.

    Args:
        sequence: with ``det`` (scores already mapped, e.g. by ``load_sequence``'s auto rule)
            and an image folder.
        config: see :class:`ThroughputConfig`.
    Raises:
        PolyceptaError: no detections or images, too few frames for the warm-up, missing
            weights (unless ``random_backbone``), or a model trained on other weights.
    """
    config = config or ThroughputConfig()
    frames = _prepare_frames(sequence, config.max_frames)
    warmup = config.warmup_frames
    if len(frames.numbers) <= warmup:
        raise PolyceptaError(
            f"{len(frames.numbers)} frames leave none to time after {warmup} warm-up frames"
        )
    weights = None if config.random_backbone else config.weights
    model, model_description, meta = resolve_model(config.model)
    load_before = load_average()
    frame_rate = sequence.info.frame_rate
    timed = slice(warmup, None)

    with thread_limits(config.threads):
        embedders, fingerprint = _embedders(config, weights)
        _check_fingerprint(meta, fingerprint, config.random_backbone)
        image_seconds, embeddings, valids = _decode_and_features(frames, embedders)

        recording = RecordingBank(AppearanceStateBank(model))
        precomputed = PrecomputedEmbedder(
            _embedding_table(frames, embeddings, valids), config.crop, fingerprint
        )
        cue = make_cue("polycepta", precomputed, bank=recording)
        assoc = _associate(frames, config.tracker, frame_rate, cue, recording)
        bank_in_tracker = np.array(recording.seconds)
        states = _evolve_states(model, recording)

        trackers = {
            label: Tracker(
                config.tracker,
                make_cue("polycepta", embedders[label], bank=AppearanceStateBank(model)),
                frame_rate=frame_rate,
            )
            for label in ("torch channels_last", "onnxruntime")
            if label in embedders
        }
        full = _full_system(frames, trackers)

    crops = int(sum(int(v.sum()) for v in valids[timed]))
    n_updates = sum(len(x) for ops in recording.frames[timed] for x in _update_args(ops))
    seconds = {"decode": image_seconds["decode"]}
    seconds |= {f"features/{_slug(label)}": image_seconds[label] for label in embedders}
    seconds |= {f"states/{name}": t for name, t in states.items()}
    seconds["association/tracker"] = assoc["tracker"]
    seconds["association/fusion-assignment"] = assoc["tracker"] - bank_in_tracker
    seconds["association/motion-only"] = assoc["motion"]
    seconds |= {f"full/{_slug(label)}": t for label, t in full.items()}
    stages = []
    for key, (label, component) in STAGES.items():
        if key not in seconds:
            continue
        group = key.split("/")[0]
        counted = {"features": (crops, "crops"), "states": (n_updates, "track updates")}
        items, item_name = counted.get(group, (None, None))
        stages.append(
            StageRate.from_times(key, label, component, seconds[key][timed], items, item_name)
        )

    timed_dets = frames.dets[timed]
    machine = machine_info()
    machine["load_average_before"] = load_before
    machine["load_average_after"] = load_average()
    return ThroughputReport(
        sequence=sequence.info.name,
        frames=len(timed_dets),
        warmup_frames=warmup,
        threads=config.threads,
        image_size=(sequence.info.width, sequence.info.height),
        mean_detections=float(np.mean([len(d) for d in timed_dets])),
        mean_embedded=float(
            np.mean([_high_count(d, config.tracker.high_thresh) for d in timed_dets])
        ),
        mean_state_updates=n_updates / len(timed_dets),
        model=model_description,
        weights="random initialisation" if weights is None else str(weights),
        stages=stages,
        machine=machine,
    )


def _update_args(ops: list[tuple[str, tuple]]) -> list[np.ndarray]:
    """Track ids (k,) of each ``update`` among a frame's recorded bank operations."""
    return [args[0] for name, args in ops if name == "update"]


# --------------------------------------------------------------------------- tables

TABLE_HEADER = (
    "component",
    "ours (Hz)",
    "ours (items/s)",
    "median / p95 ms",
    f"paper (Hz; {PAPER_SETUP})",
    "ours / paper",
    "target (Hz)",
)


def _number(value: float) -> str:
    return f"{value:,.0f}" if value >= 100 else f"{value:,.1f}"


def _target(stage: StageRate) -> str:
    key = (
        "motion"
        if stage.key == "association/motion-only"
        else "full"
        if stage.component == "full"
        else None
    )
    if key is None:
        return ""
    met = "met" if stage.hz >= TARGET_HZ[key] else "NOT met"
    return f">= {TARGET_HZ[key]:,.0f} ({met})"


def table_rows(report: ThroughputReport) -> list[tuple[str, ...]]:
    """One row per stage, columns as :data:`TABLE_HEADER`."""
    rows = []
    for stage in report.stages:
        items = "" if stage.items is None else f"{_number(stage.items_per_s)} {stage.item_name}/s"
        paper = ratio = ""
        if stage.component is not None:
            paper_hz = PAPER_HZ[stage.component]
            paper = f"{paper_hz:,.2f} ({PAPER_LABELS[stage.component]})"
            ratio = f"{stage.hz / paper_hz:.2f}"
        latency = f"{stage.median_ms:.2f} / {stage.p95_ms:.2f}"
        rows.append((stage.label, _number(stage.hz), items, latency, paper, ratio, _target(stage)))
    return rows


def summary_lines(report: ThroughputReport) -> list[str]:
    m = report.machine
    width, height = report.image_size
    return [
        f"Sequence {report.sequence} ({width}x{height}): {report.frames} timed frames after "
        f"{report.warmup_frames} warm-up frames; {report.threads} threads "
        "(torch, onnxruntime, OpenCV).",
        f"Detections per frame: {report.mean_detections:.2f} (after the score rule); "
        f"{report.mean_embedded:.2f} high-score (embedded by the tracker); "
        f"{report.mean_state_updates:.2f} appearance-state updates.",
        f"Model: {report.model}. Backbone weights: {report.weights}.",
        f"Machine: {m['cpu']}, {m['cores']} cores visible; torch {m['torch']}, onnxruntime "
        f"{m['onnxruntime']}, OpenCV {m['opencv']}, numpy {m['numpy']}; {m['date']}; load "
        f"average {m['load_average_before']} before, {m['load_average_after']} after.",
    ]


def format_table(report: ThroughputReport) -> str:
    """The report as aligned plain text for the terminal."""
    rows = [TABLE_HEADER, *table_rows(report)]
    widths = [max(len(r[c]) for r in rows) for c in range(len(TABLE_HEADER))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join([*summary_lines(report), "", *(line.rstrip() for line in lines)])


def format_markdown(report: ThroughputReport) -> str:
    """The report as a markdown table (for the README) with its summary lines above."""
    lines = [f"- {line}" for line in summary_lines(report)]
    lines += ["", "| " + " | ".join(TABLE_HEADER) + " |", "|---|" + "---:|" * 5 + "---|"]
    lines += ["| " + " | ".join(row) + " |" for row in table_rows(report)]
    return "\n".join(lines) + "\n"


def write_json(report: ThroughputReport, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report.to_dict(), indent=2, allow_nan=False) + "\n")
    return path


def write_markdown(report: ThroughputReport, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(format_markdown(report))
    return path
