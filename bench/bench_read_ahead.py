"""Frames per second of the whole tracking loop, lever by lever, side by side.

    python bench/bench_read_ahead.py [SEQ ...] [--synthetic] [--cue reid] [--repeats 3]
        [--threads 2]

Each sequence (default: MOT16-09 and the first 30 frames of MOT16-04 under the shared data) is
tracked, JPEG decoding included, four ways that add one lever each: "before" (each full-size
frame read when the tracker needs it, every high detection embedded), "+ skip clear crops"
(``TrackerConfig.embed_when_clear=False``), "+ read-ahead" (:func:`polycepta.io.frames.
read_ahead` decodes the next frames in a background thread) and "+ auto reduce" (1080p
decoded at half size): the last is the defaults. They are alternated ``--repeats`` times in
one run and the best of each is printed with its ratio to the first (machines are noisy).
Read-ahead must not change the tracks. ``--synthetic`` adds a generated 1080p stream of about
40 people a frame (100 frames, JPEG).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from paths import data_root
from polycepta.data.synthetic import SyntheticConfig, write_sequence
from polycepta.io.frames import ImageFolderSource
from polycepta.io.mot import load_sequence
from polycepta.tracking.build import AppearanceOptions, build_embedder, build_tracker
from polycepta.tracking.config import TrackerConfig
from polycepta.tracking.sequence import track_sequence

DEFAULT_SEQUENCES = [
    data_root() / "MOT16/train/MOT16-09",
    data_root() / "MOT16/train-first30/MOT16-04",
]


# A crowded 1080p stream: about 40 detections a frame (52 people in view at the start).
SYNTHETIC_CROWD = SyntheticConfig(
    name="SYN-1080P-40",
    n_frames=100,
    width=1920,
    height=1080,
    n_objects=52,
    enter_rate=0.3,
    min_height=0.12,
    max_height=0.3,
    figure="person",
    seed=3,
)


MODES = ("before", "+ skip clear crops", "+ read-ahead", "+ auto reduce")


def _run(seq, trackers, mode: str) -> tuple[float, np.ndarray]:
    images = ImageFolderSource(seq.info)
    frames = range(1, seq.info.length + 1)
    tracker = trackers[mode == "before"]
    source, reduce = None, None  # the defaults: read-ahead, auto reduction
    if mode in MODES[:2]:
        source = ((f, images.read(f)) for f in frames)  # each frame when the tracker needs it
    elif mode == "+ read-ahead":
        reduce = 1
    started = time.perf_counter()
    table = track_sequence(seq, tracker, progress=False, frame_source=source, decode_reduce=reduce)
    return time.perf_counter() - started, np.column_stack([table.frame, table.track_id, table.box])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sequences", nargs="*", type=Path, default=DEFAULT_SEQUENCES)
    parser.add_argument("--cue", default="reid")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2, help="embedder threads (default 2)")
    parser.add_argument("--synthetic", action="store_true", help="add a 1080p 40-person stream")
    args = parser.parse_args()
    if args.synthetic:
        folder = Path(tempfile.mkdtemp(prefix="polycepta-crowd-"))
        args.sequences = [*args.sequences, write_sequence(folder, SYNTHETIC_CROWD)]
    options = AppearanceOptions(cue=args.cue, threads=args.threads)
    embedder = build_embedder(options)
    print("| sequence | frames | dets/frame | " + " | ".join(f"{m} fps" for m in MODES) + " |")
    print("|---|---|---|" + "---|" * len(MODES))
    for folder in args.sequences:
        seq = load_sequence(folder)
        trackers = [
            build_tracker(config, options, seq.info.frame_rate, embedder=embedder)
            for config in (TrackerConfig(), TrackerConfig(embed_when_clear=True))
        ]
        _run(seq, trackers, MODES[-1])  # warm-up: caches, ONNX sessions, page cache
        best = dict.fromkeys(MODES, np.inf)
        rows = {}
        for _ in range(args.repeats):
            for mode in MODES:
                seconds, rows[mode] = _run(seq, trackers, mode)
                best[mode] = min(best[mode], seconds)
        if not np.array_equal(rows[MODES[1]], rows[MODES[2]]):  # same tracks, same order
            raise SystemExit(f"{seq.info.name}: tracks differ with read-ahead")
        n = seq.info.length
        fps = [n / best[m] for m in MODES]
        cells = " | ".join(f"{f:.1f} ({f / fps[0]:.2f}x)" for f in fps)
        print(f"| {seq.info.name} | {n} | {len(seq.det) / n:.1f} | {cells} |", flush=True)


if __name__ == "__main__":
    main()
