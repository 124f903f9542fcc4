"""The paper's efficiency table (Table "Computational throughput"), measured on a real sequence.

:func:`measure_throughput` runs the pipeline's stages over the same frames of one sequence, each
timed on its own with :func:`time.perf_counter` around exactly that stage, on a fixed number of
CPU threads (torch, onnxruntime and OpenCV):

* image decoding: :func:`polycepta.io.frames.read_image` of each frame (JPEG read + decode), at
  the tracker's reduction (1080p at half size by default);
* feature extraction: ``crop_batch`` + backbone on the crops the full system's tracker asked
  for on that frame, for torch eager (NCHW), torch channels_last and onnxruntime (BatchNorm
  folded, as the tracker runs them); images are decoded outside the timed region;
* Polycepta state evolution: the state-bank operations (predict, update, add, remove) the
  tracker made on each frame, replayed on a fresh bank; and the bare step
  ``(x (k, 576), h (k, 24)) -> (x_hat, h)`` on the same per-frame batches, eager and TorchScript;
* object association: ``Tracker.update`` with the Polycepta cue but embeddings precomputed; the
  state-bank time inside it is measured too, so the fusion + assignment part is reported alone;
  and the motion-only tracker (no appearance cue);
* the full system: decode + crops + backbone + states + fusion + assignment, per frame, with
  onnxruntime and with torch (channels_last) as the backbone runtime, and with the next frames
  decoded in a background thread as ``polycepta track`` does (:mod:`polycepta.profiling.
  pipeline`). Decode + features + association add up to the first sequential full system.

Every stage and variant gets its own pass over the frames (see :func:`_time_frames` for why they
do not take turns). The first ``warmup_frames`` frames of every pass are run but not timed
(first calls allocate, create oneDNN primitives and let TorchScript profile). Rates are frames
(or crops) divided by the summed per-frame seconds.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from polycepta.appearance.checkpoint import DEFAULT_MODEL, check_model_backbone, load_polycepta
from polycepta.appearance.model import Polycepta
from polycepta.appearance.reading import DEFAULT_READ
from polycepta.appearance.states import AppearanceStateBank
from polycepta.embedding.backbone import backbone_fingerprint, load_backbone
from polycepta.embedding.cache import EmbeddingTable
from polycepta.embedding.crops import CropConfig, box_pixels
from polycepta.embedding.embedder import (
    TorchEmbedder,
    cached_onnx_embedder,
    crop_for,
    onnxruntime_available,
)
from polycepta.io.frames import auto_decode_reduce, reduced_size
from polycepta.profiling.machine import load_average, machine_info, thread_limits
from polycepta.profiling.pipeline import (
    Frames,
    RecordingEmbedder,
    full_system,
    full_system_read_ahead,
)
from polycepta.profiling.report import STAGES, StageRate, ThroughputReport
from polycepta.profiling.states import RecordingBank, evolve_states, update_ids
from polycepta.profiling.timing import time_frames
from polycepta.structures import PolyceptaError, Sequence
from polycepta.tracking.build import PrecomputedEmbedder
from polycepta.tracking.config import TrackerConfig
from polycepta.tracking.cues import make_cue
from polycepta.tracking.tracker import Tracker

BACKENDS = ("auto", "torch", "onnx")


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
        crop: crop size of the backbone input; None: the size the backbone's weights were
            trained for, as ``track`` crops (128 x 64 for the shipped backbone).
        onnx_cache_dir: where the ONNX export of the backbone is kept (None: the user cache).
        decode_reduce: decode frames this many times smaller on each side (1, 2 or 4); None:
            the tracker's default for the sequence (:func:`polycepta.io.frames.
            auto_decode_reduce`).
        polycepta_read: what a memory cell's tracks expect after a gap, as
            ``track --polycepta-read`` (:data:`polycepta.appearance.reading.READS`).
    """

    max_frames: int | None = None
    warmup_frames: int = 10
    threads: int = 2
    backend: str = "auto"
    weights: Path | None = None
    random_backbone: bool = False
    model: Path | None = None
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    crop: CropConfig | None = None
    onnx_cache_dir: Path | None = None
    decode_reduce: int | None = None
    polycepta_read: str = DEFAULT_READ

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise PolyceptaError(f"backend must be one of {', '.join(BACKENDS)}: {self.backend!r}")
        if self.threads < 1:
            raise PolyceptaError(f"threads must be >= 1, got {self.threads}")
        if self.warmup_frames < 0:
            raise PolyceptaError(f"warmup_frames must be >= 0, got {self.warmup_frames}")
        if self.max_frames is not None and self.max_frames < 1:
            raise PolyceptaError(f"max_frames must be >= 1, got {self.max_frames}")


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


# --------------------------------------------------------------------------- measurement


def _prepare_frames(sequence: Sequence, config: ThroughputConfig) -> Frames:
    info, det = sequence.info, sequence.det
    if det is None:
        raise PolyceptaError(f"sequence {info.name} has no detections to benchmark with")
    if info.image_dir is None:
        raise PolyceptaError(f"sequence {info.name} has no image folder: frames cannot be read")
    max_frames = config.max_frames
    last = info.length if max_frames is None else min(max_frames, info.length)
    numbers = list(range(1, last + 1))
    dets = []
    for frame in numbers:
        rows = det.rows_at(frame)
        dets.append(np.column_stack([det.box[rows], det.score[rows], det.cls[rows]]))
    reduce = config.decode_reduce or auto_decode_reduce(info.height)
    return Frames(numbers, dets, [info.image_path(f) for f in numbers], reduce)


def _embedders(config: ThroughputConfig, backbone) -> tuple[dict, str]:
    """{label: embedder} of the measured runtimes, and the backbone fingerprint."""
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


def _slug(label: str) -> str:
    return label.replace(" ", "-").replace("_", "-")


def _features(frames: Frames, embedders: dict, asked: list[np.ndarray]) -> dict:
    """Each runtime's crops + backbone (the embedder's own call) on the boxes ``asked`` (per
    frame, decoded-image pixels), on frames decoded untimed: {runtime label: seconds (F,)}."""
    image: list[np.ndarray] = []  # the current frame, decoded by ``prepare``

    def decode(i: int) -> None:
        image[:] = [frames.image(i)]

    seconds = {}
    for label, embedder in embedders.items():

        def work(i: int, embedder=embedder) -> None:
            embedder(image[0], asked[i])

        seconds[label] = time_frames(len(frames.dets), work, prepare=decode)
    return seconds


def _all_embeddings(frames: Frames, embedder) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Untimed: every detection's embedding (n, d_f) and validity (n,) per frame, as the
    tracker crops them (decoded-image pixels)."""
    pairs = [embedder(frames.image(i), d[:, :4] * frames.scale) for i, d in enumerate(frames.dets)]
    return [p[0] for p in pairs], [p[1] for p in pairs]


def _embedding_table(frames: Frames, embeddings, valids) -> EmbeddingTable:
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


def _associate(frames: Frames, config: TrackerConfig, frame_rate: float, cue, recording):
    """The Polycepta-cue tracker (embeddings precomputed, bank recorded), then the motion-only
    tracker. Returns {"tracker", "motion": seconds (F,)}."""
    n = len(frames.dets)
    with_cue = Tracker(config, cue, frame_rate=frame_rate)
    motion = Tracker(config, frame_rate=frame_rate)
    return {
        "tracker": time_frames(
            n, lambda i: with_cue.update(frames.dets[i]), prepare=lambda i: recording.next_frame()
        ),
        "motion": time_frames(n, lambda i: motion.update(frames.dets[i])),
    }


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
    frames = _prepare_frames(sequence, config)
    warmup = config.warmup_frames
    if len(frames.numbers) <= warmup:
        raise PolyceptaError(
            f"{len(frames.numbers)} frames leave none to time after {warmup} warm-up frames"
        )
    model, model_description, meta = resolve_model(config.model)
    backbone, config = backbone_and_crop(config)
    load_before = load_average()
    with thread_limits(config.threads):
        seconds, asked, recording = _time_stages(
            frames, config, model, meta, backbone, sequence.info.frame_rate
        )
    timed = slice(warmup, None)
    info = sequence.info
    shape = reduced_size(info.height, info.width, frames.reduce)
    crops = int(sum(int(box_pixels(b, shape, config.crop)[1].sum()) for b in asked[timed]))
    n_updates = sum(len(x) for ops in recording.frames[timed] for x in update_ids(ops))
    counted = {"features": (crops, "crops"), "states": (n_updates, "track updates")}
    stages = [
        StageRate.from_times(
            key,
            label,
            component,
            seconds[key][timed],
            *counted.get(key.split("/")[0], (None, None)),
        )
        for key, (label, component) in STAGES.items()
        if key in seconds
    ]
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
        mean_embedded=float(np.mean([len(b) for b in asked[timed]])),
        mean_state_updates=n_updates / len(timed_dets),
        model=model_description,
        weights=_weights_description(config),
        stages=stages,
        machine=machine,
    )


def backbone_and_crop(config: ThroughputConfig) -> tuple[object, ThroughputConfig]:
    """The measured backbone, and ``config`` with its crop resolved as ``track`` resolves it
    (None: the size the backbone's weights were trained for)."""
    weights = None if config.random_backbone else config.weights
    backbone = load_backbone(weights, random_init=config.random_backbone)
    return backbone, dataclasses.replace(config, crop=config.crop or crop_for(backbone))


def _weights_description(config: ThroughputConfig) -> str:
    if config.random_backbone:
        return "random initialisation"
    return str(config.weights) if config.weights is not None else "the shipped backbone"


def _time_stages(
    frames: Frames,
    config: ThroughputConfig,
    model: Polycepta,
    meta: dict,
    backbone,
    frame_rate: float,
) -> tuple[dict[str, np.ndarray], list[np.ndarray], RecordingBank]:
    """Every stage's pass: -> ({stage key: seconds (F,)}, the boxes the first full system's
    tracker embedded (k, 4) per frame, the recorded state-bank operations of the association
    pass)."""
    embedders, fingerprint = _embedders(config, backbone)
    check_model_backbone(meta, fingerprint, config.random_backbone)
    seconds = {"decode": time_frames(len(frames.dets), frames.image)}
    full_runtimes = [rt for rt in ("onnxruntime", "torch channels_last") if rt in embedders]
    asked: list[np.ndarray] = []
    for label in full_runtimes:
        recording_embedder = RecordingEmbedder(embedders[label])
        seconds[f"full/{_slug(label)}"] = full_system(
            frames, _tracker(config, model, recording_embedder, frame_rate), recording_embedder
        )
        asked = asked or recording_embedder.boxes
    if full_runtimes:
        label = full_runtimes[0]
        tracker = _tracker(config, model, embedders[label], frame_rate)
        seconds[f"full/{_slug(label)}-read-ahead"] = full_system_read_ahead(frames, tracker)
    else:  # no full system: the features stage takes every detection
        asked = [d[:, :4] * frames.scale for d in frames.dets]
    features = _features(frames, embedders, asked)
    seconds |= {f"features/{_slug(label)}": t for label, t in features.items()}

    embeddings, valids = _all_embeddings(frames, next(reversed(embedders.values())))
    recording = RecordingBank(AppearanceStateBank(model, read=config.polycepta_read))
    precomputed = PrecomputedEmbedder(
        _embedding_table(frames, embeddings, valids), config.crop, fingerprint
    )
    cue = make_cue("polycepta", precomputed, bank=recording)
    assoc = _associate(frames, config.tracker, frame_rate, cue, recording)
    seconds |= {f"states/{name}": t for name, t in evolve_states(model, recording).items()}
    seconds["association/tracker"] = assoc["tracker"]
    seconds["association/fusion-assignment"] = assoc["tracker"] - np.array(recording.seconds)
    seconds["association/motion-only"] = assoc["motion"]
    if full_runtimes:
        # What the sequential full system should cost if the stages are measured right.
        parts = ("decode", f"features/{_slug(full_runtimes[0])}", "association/tracker")
        seconds["full/stages-summed"] = sum(seconds[k] for k in parts)
    return seconds, asked, recording


def _tracker(config: ThroughputConfig, model: Polycepta, embedder, frame_rate: float) -> Tracker:
    """A fresh Polycepta-cue tracker on ``embedder`` with a fresh state bank."""
    bank = AppearanceStateBank(model, read=config.polycepta_read)
    cue = make_cue("polycepta", embedder, bank=bank)
    return Tracker(config.tracker, cue, frame_rate=frame_rate)
