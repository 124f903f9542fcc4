"""A long tracking stream: memory, state-bank size, live tracks and time per frame stay flat.

    python bench/bench_long_run.py [--frames 10000] [--seed 0] [--threads 1]

No images are rendered: a stationary stream of synthetic objects that enter through a border,
cross the view and leave (a few hundred over 10,000 frames) gives detections (noisy boxes,
misses, a few false positives) and per-object random embeddings (+ noise per frame), which
drive ``Tracker.update`` directly, once with the ``polycepta`` cue (an
:class:`AppearanceStateBank` of an untrained ``Polycepta()``) and once with the ``reid`` cue.

Printed per cue, for the first and the last window of frames: ms per frame (wall and process
CPU), RSS and tracemalloc memory, state-bank rows (capacity) and held tracks, live tracker
tracks. The stream and the run loop live in :mod:`polycepta.profiling.long_run`;
tests/test_long_run.py runs them on a shorter stream and asserts it is flat.
"""

from __future__ import annotations

import argparse
import time

import torch

from polycepta.profiling.long_run import StreamConfig, make_stream, run_stream, window_summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=10_000)
    parser.add_argument("--window", type=int, default=1_000, help="frames per start/end window")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--no-trace", action="store_true", help="skip tracemalloc (faster)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    started = time.perf_counter()
    stream = make_stream(StreamConfig(frames=args.frames, seed=args.seed))
    print(
        f"stream: {args.frames} frames, {stream.n_objects} objects, {len(stream.frame)} "
        f"detections ({time.perf_counter() - started:.1f} s to generate); torch threads "
        f"{args.threads}"
    )
    window = min(args.window, args.frames // 2)
    for cue in ("polycepta", "reid"):
        started = time.perf_counter()
        record = run_stream(cue, stream, trace_memory=not args.no_trace)
        print(
            f"\n{cue}: {time.perf_counter() - started:.1f} s, {record.max_id} ids handed out, "
            f"ids that came back after removal: {len(record.reappeared)}, frames where the "
            f"cue's tracks differed from the tracker's: {len(record.mismatched_frames)}"
        )
        print(
            f"{'window':>14} | {'ms/frame':>8} | {'cpu ms':>6} | {'tracks':>6} | "
            f"{'bank rows':>9} | {'bank tracks':>11} | {'traced MiB':>10} | {'RSS MiB':>7}"
        )
        for name, frames in (
            (f"first {window}", slice(0, window)),
            (f"last {window}", slice(args.frames - window, args.frames)),
        ):
            s = window_summary(record, frames)
            print(
                f"{name:>14} | {s['wall_ms']:8.3f} | {s['cpu_ms']:6.3f} | {s['tracks']:6.1f} | "
                f"{s['bank_rows']:9.0f} | {s['bank_tracks']:11.1f} | {s['traced_mib']:10.3f} | "
                f"{s['rss_mib']:7.1f}"
            )


if __name__ == "__main__":
    main()
