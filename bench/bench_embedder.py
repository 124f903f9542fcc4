"""Crops per second through the embedder: torch eager vs torch channels_last vs onnxruntime.

For each crop size (default 256x128 and the alternatives 224x224, 192x96, 128x64) and batch
size (MOT16-09's mean detections per frame, and 64), times ``embed_crops`` on a prepared batch
of real MOT16-09 detection crops (random pixels when the data is absent) for: torch eager
(contiguous NCHW), torch channels_last, torch channels_last with BatchNorm folded into the
convolutions (the TorchEmbedder default), and onnxruntime; plus ``crop_batch`` (cropping and
normalising from decoded frames) for the same boxes. Variants run round-robin.

    python bench/bench_embedder.py [--threads 2] [--seconds 4] [--weights PATH] [--sizes 128x64]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np
import torch

from paths import shared_root
from polycepta.embedding.backbone import load_backbone
from polycepta.embedding.crops import CropConfig, crop_batch
from polycepta.embedding.embedder import TorchEmbedder, cached_onnx_embedder

CROP_SIZES = ((256, 128), (224, 224), (192, 96), (128, 64))
LARGE_BATCH = 64
WARMUP_RUNS = 3
MIN_RUNS = 5
FALLBACK_MEAN_DETECTIONS = 11  # MOT16-09 public DPM detections: 5,976 rows / 525 frames
FRAMES_FOR_CROPS = 12  # enough frames for LARGE_BATCH real detection boxes


def load_frames(limit: int) -> tuple[list[tuple[np.ndarray, np.ndarray]], float, str]:
    """[(image, det boxes (k, 4))] of MOT16-09's first frames, its mean detections per frame,
    and a description of the source; random frames when the data is missing."""
    folder = shared_root() / "data" / "MOT16" / "train" / "MOT16-09"
    if (folder / "det" / "det.txt").is_file():
        from polycepta.io.frames import read_image
        from polycepta.io.mot import load_sequence

        sequence = load_sequence(folder, with_gt=False)
        det = sequence.det
        mean = len(det) / sequence.info.length
        frames = [
            (read_image(sequence.info.image_path(f)), det.box[det.rows_at(f)])
            for f in range(1, limit + 1)
        ]
        return frames, mean, "MOT16-09 DPM detections"
    rng = np.random.default_rng(0)
    frames = []
    for _ in range(limit):
        image = rng.integers(0, 256, (1080, 1920, 3), dtype=np.uint8)
        x1 = rng.uniform(0, 1700, (FALLBACK_MEAN_DETECTIONS, 1))
        y1 = rng.uniform(0, 600, (FALLBACK_MEAN_DETECTIONS, 1))
        w = rng.uniform(40, 200, (FALLBACK_MEAN_DETECTIONS, 1))
        frames.append((image, np.hstack([x1, y1, x1 + w, y1 + 2.5 * w])))
    return frames, float(FALLBACK_MEAN_DETECTIONS), "random pixels (MOT16-09 not found)"


def time_interleaved(fns: dict, seconds: float) -> dict[str, float]:
    """Median seconds of one call of each function, calling them in turn (round-robin) for
    about ``seconds``: on a shared machine, load changes then hit every variant alike."""
    for fn in fns.values():
        for _ in range(WARMUP_RUNS):
            fn()
    times: dict[str, list[float]] = {name: [] for name in fns}
    start = time.perf_counter()
    while min(map(len, times.values())) < MIN_RUNS or time.perf_counter() - start < seconds:
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(t) for name, t in times.items()}


def batch_of(frames, crop: CropConfig, n: int) -> tuple[torch.Tensor, list]:
    """(n, 3, h, w) real crops, and the (image, boxes) pieces that give them."""
    pieces, parts, count = [], [], 0
    for image, boxes in frames:
        take = boxes[: n - count]
        batch, valid = crop_batch(image, take, crop)
        parts.append(batch[torch.from_numpy(valid)])
        pieces.append((image, take))
        count += len(take)
        if count >= n:
            break
    batch = torch.cat(parts)
    reps = -(-n // len(batch))  # pad by repetition when fewer valid boxes than asked
    return batch.repeat(reps, 1, 1, 1)[:n].contiguous(), pieces


def crop_all(pieces: list, crop: CropConfig) -> None:
    for image, boxes in pieces:
        crop_batch(image, boxes, crop)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=4.0, help="timing per table row")
    parser.add_argument("--weights", type=Path, help="backbone (default: the shipped one)")
    parser.add_argument(
        "--sizes", nargs="+", default=[f"{h}x{w}" for h, w in CROP_SIZES], help="HxW crop sizes"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    weights = args.weights
    backbone = load_backbone(weights)
    frames, mean_dets, source = load_frames(FRAMES_FOR_CROPS)
    batches = (round(mean_dets), LARGE_BATCH)
    print(f"crops: {source}; weights: {weights or 'shipped'}; threads: {args.threads}")
    print(f"torch {torch.__version__}, {os.cpu_count()} CPUs visible\n")

    header = (
        "| crop | batch | eager crops/s | channels_last | channels_last+BN-fused | onnxruntime "
        "| cl / eager | cl+fused / eager | onnx / eager | crop_batch ms |"
    )
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    with tempfile.TemporaryDirectory() as onnx_dir:
        for size in args.sizes:
            height, width = (int(v) for v in size.split("x"))
            crop = CropConfig(height, width)
            embedders = {
                "eager": TorchEmbedder(backbone, crop, channels_last=False, fuse_bn=False),
                "cl": TorchEmbedder(backbone, crop, channels_last=True, fuse_bn=False),
                "cl_fused": TorchEmbedder(backbone, crop, channels_last=True, fuse_bn=True),
                "onnx": cached_onnx_embedder(backbone, crop, args.threads, Path(onnx_dir)),
            }
            for n in batches:
                batch, pieces = batch_of(frames, crop, n)
                calls = {name: partial(e.embed_crops, batch) for name, e in embedders.items()}
                calls["crop"] = partial(crop_all, pieces, crop)
                seconds = time_interleaved(calls, args.seconds)
                rate = {name: n / t for name, t in seconds.items()}
                ratio = {name: rate[name] / rate["eager"] for name in embedders}
                print(
                    f"| {height}x{width} | {n} | {rate['eager']:.0f} | {rate['cl']:.0f} "
                    f"| {rate['cl_fused']:.0f} | {rate['onnx']:.0f} | {ratio['cl']:.2f} "
                    f"| {ratio['cl_fused']:.2f} | {ratio['onnx']:.2f} "
                    f"| {seconds['crop'] * 1e3:.1f} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
