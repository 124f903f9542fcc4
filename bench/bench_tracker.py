"""Frames per second of the motion-only tracker on MOT16-09 public (DPM) detections.

Usage: python bench/bench_tracker.py [--sequence DIR] [--repeats 5]

Detections are read from det/det.txt with numpy (no polycepta.io), scores prepared as in
shared/benchmarks/peers.md: scores already in [0, 1] are kept; otherwise (DPM) keep raw
score >= 0, then map with the logistic 1/(1+e^-s). The frame rate comes from seqinfo.ini.
Timing covers the ``Tracker.update`` calls only (no file I/O), like the peers' FPS column;
the median over repeats is reported, as wall-clock and as process CPU time (the latter is less
disturbed by other jobs on a shared machine).
"""

from __future__ import annotations

import argparse
import configparser
import statistics
import time
from pathlib import Path

import numpy as np

from paths import data_root
from polycepta.tracking import Tracker, TrackerConfig

DEFAULT_SEQUENCE = "MOT16/train/MOT16-09"
DPM_DECISION_BOUNDARY = 0.0  # DPM scores below 0 are the detector's own rejections


def load_frames(det_file: Path) -> list[np.ndarray]:
    """det.txt -> one (n, 5) x1, y1, x2, y2, score array per frame 1..last."""
    rows = np.loadtxt(det_file, delimiter=",", ndmin=2)
    scores = rows[:, 6]
    if scores.min() < 0.0 or scores.max() > 1.0:  # raw detector margins
        rows = rows[scores >= DPM_DECISION_BOUNDARY]
        scores = 1.0 / (1.0 + np.exp(-rows[:, 6]))
    frame = rows[:, 0].astype(np.int64)
    boxes = rows[:, 2:6].copy()
    boxes[:, 2:] += boxes[:, :2]
    dets = np.column_stack([boxes, scores])
    return [dets[frame == f] for f in range(1, frame.max() + 1)]


def run_once(tracker: Tracker, frames: list[np.ndarray]) -> tuple[float, float, int]:
    """-> wall seconds, process CPU seconds, output rows."""
    tracker.reset()
    rows = 0
    start, cpu_start = time.perf_counter(), time.process_time()
    for dets in frames:
        rows += len(tracker.update(dets))
    return time.perf_counter() - start, time.process_time() - cpu_start, rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequence", type=Path, default=data_root() / DEFAULT_SEQUENCE)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    det_file = args.sequence / "det" / "det.txt"
    if not det_file.exists():
        raise SystemExit(f"{det_file}: not found (set POLYCEPTA_DATA)")
    frames = load_frames(det_file)
    seqinfo = configparser.ConfigParser()
    seqinfo.read(args.sequence / "seqinfo.ini")
    tracker = Tracker(TrackerConfig(), frame_rate=float(seqinfo["Sequence"]["frameRate"]))
    run_once(tracker, frames)  # warm-up
    times, cpu_times = [], []
    for _ in range(args.repeats):
        seconds, cpu_seconds, rows = run_once(tracker, frames)
        times.append(seconds)
        cpu_times.append(cpu_seconds)
    median = statistics.median(times)
    cpu_median = statistics.median(cpu_times)
    n_dets = sum(len(f) for f in frames)
    print(f"{args.sequence.name}: {len(frames)} frames, {n_dets} detections, {rows} output rows")
    print(
        f"motion-only tracker: {len(frames) / median:,.0f} frames/s "
        f"(median of {args.repeats}, {1e3 * median / len(frames):.3f} ms/frame); "
        f"by process CPU time {len(frames) / cpu_median:,.0f} frames/s"
    )


if __name__ == "__main__":
    main()
