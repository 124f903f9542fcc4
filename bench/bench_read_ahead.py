"""Frames per second of the whole tracking loop with and without reading frames ahead.

    python bench/bench_read_ahead.py [SEQ ...] [--cue reid] [--repeats 3]

Each sequence (default: MOT16-09 and the first 30 frames of MOT16-04 under the shared data) is
tracked with the defaults, JPEG decoding included, once reading each frame when the tracker
needs it and once with :func:`polycepta.io.frames.read_ahead` decoding the next frames in a
background thread; the two are alternated ``--repeats`` times in one run and the best of each
is printed with their ratio (machines are noisy). The tracks must be identical.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from polycepta.io.frames import ImageFolderSource, read_ahead
from polycepta.io.mot import load_sequence
from polycepta.tracking.build import AppearanceOptions, build_embedder, build_tracker
from polycepta.tracking.config import TrackerConfig
from polycepta.tracking.tracker import track_sequence

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
DEFAULT_SEQUENCES = [DATA / "MOT16/train/MOT16-09", DATA / "MOT16/train-first30/MOT16-04"]


def _run(seq, tracker, ahead: bool) -> tuple[float, np.ndarray]:
    source = None
    if ahead:
        images = ImageFolderSource(seq.info)
        source = read_ahead(range(1, seq.info.length + 1), images.read)
    started = time.perf_counter()
    table = track_sequence(seq, tracker, progress=False, frame_source=source)
    return time.perf_counter() - started, np.column_stack([table.frame, table.track_id, table.box])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sequences", nargs="*", type=Path, default=DEFAULT_SEQUENCES)
    parser.add_argument("--cue", default="reid")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    options = AppearanceOptions(cue=args.cue)
    embedder = build_embedder(options)
    print("| sequence | frames | dets/frame | serial fps | read-ahead fps | ratio |")
    print("|---|---|---|---|---|---|")
    for folder in args.sequences:
        seq = load_sequence(folder)
        tracker = build_tracker(TrackerConfig(), options, seq.info.frame_rate, embedder=embedder)
        _run(seq, tracker, True)  # warm-up: caches, ONNX sessions, page cache
        best = {False: np.inf, True: np.inf}
        rows = {}
        for _ in range(args.repeats):
            for ahead in (False, True):
                seconds, rows[ahead] = _run(seq, tracker, ahead)
                best[ahead] = min(best[ahead], seconds)
        if not np.array_equal(rows[False], rows[True]):  # same tracks, same order
            raise SystemExit(f"{seq.info.name}: tracks differ with read-ahead")
        n = seq.info.length
        per_frame = len(seq.det) / n
        serial, ahead = n / best[False], n / best[True]
        print(
            f"| {seq.info.name} | {n} | {per_frame:.1f} | {serial:.1f} | {ahead:.1f} | "
            f"{ahead / serial:.2f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
