"""What each setting of the camera-motion estimate costs and how far it lands from the truth.

    python bench/camera_motion_cost.py [--variant JSON ...] [--threads 1]

Every variant is a dict of :class:`~polycepta.tracking.camera_motion.CameraMotionConfig`
fields (the first is the reference; default: today's defaults and the candidates below). Each
frame is decoded once (as ``polycepta track`` decodes it: half size for 1080p) and handed to
every variant in turn, so all are timed side by side on the same frames and the same load.

Printed per variant and sequence: median / mean ms of ``estimate`` per frame, how many frames
moved (an affine other than the identity), and the median / max shift difference (px, box
pixels, at the frame's farthest corner) to the first variant; on the synthetic pan
(``panning_scenario``) the median / max error against the generator's true shift.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np

from paths import data_root
from polycepta.io.frames import auto_decode_reduce, read_image
from polycepta.io.mot import load_sequence
from polycepta.tracking.camera_motion import (
    IDENTITY,
    CameraMotionConfig,
    SparseFlowMotion,
    largest_shift,
)

MOVING = ("MOT16-05", "MOT16-10", "MOT16-11", "MOT16-13")
STATIC = ("TUD-Campus", "TUD-Stadtmitte", "PETS09-S2L1", "MOT16-09")
CANDIDATES = (
    {},
    {"max_corners": 150},
    {"window": 11},
    {"window": 9, "levels": 2},
    {"max_corners": 150, "window": 11},
    {"max_corners": 100, "window": 9, "levels": 2},
)


def sequence_frames(name: str):
    """(frame, image, boxes (n, 4), scale) of a shared sequence, decoded as ``track`` does."""
    folder = next(p for p in data_root().glob(f"**/{name}") if (p / "seqinfo.ini").is_file())
    seq = load_sequence(folder, with_gt=False)
    reduce = auto_decode_reduce(seq.info.height)
    for f in range(1, seq.info.length + 1):
        image = read_image(seq.info.image_path(f), reduce)
        yield f, image, seq.det.detections(f)[:, :4], 1.0 / reduce


def synthetic_frames():
    from polycepta.data.synthetic import render_sequence
    from polycepta.data.synthetic_config import panning_scenario

    frames, _, det = render_sequence(panning_scenario(0))
    for f, image in frames:
        yield f, image, det.detections(f)[:, :4], 1.0


def synthetic_truth() -> np.ndarray:
    """(T - 1,) the pan's true horizontal shift from each frame to the next (px)."""
    from polycepta.data.synthetic_config import camera_offset, panning_scenario

    offset = camera_offset(panning_scenario(0))
    return (offset[:-1] - offset[1:]).astype(np.float64)


def run(frames, configs: list[CameraMotionConfig]) -> tuple[np.ndarray, np.ndarray, tuple]:
    """Every variant on every frame, interleaved: affines (V, T, 2, 3), ms (V, T), (W, H)."""
    motions = [SparseFlowMotion(c) for c in configs]
    affines, ms, size = [], [], None
    for _, image, boxes, scale in frames:
        size = (image.shape[1] / scale, image.shape[0] / scale)
        row_a, row_t = [], []
        for motion in motions:
            start = time.perf_counter()
            row_a.append(motion.estimate(image, scale, boxes))
            row_t.append(1e3 * (time.perf_counter() - start))
        affines.append(row_a)
        ms.append(row_t)
    return np.array(affines).transpose(1, 0, 2, 3), np.array(ms).T, size


def report(name: str, variants, affines, ms, size, truth=None) -> list[dict]:
    rows = []
    for v, point in enumerate(variants):
        moved = int(sum(not np.array_equal(a, IDENTITY) for a in affines[v]))
        # How far apart the two estimates put the frame's farthest corner.
        gap = affines[v] - affines[0] + IDENTITY
        diff = np.array([largest_shift(a, np.array(size)) for a in gap])
        row = {
            "sequence": name,
            "variant": point,
            "ms_median": float(np.median(ms[v][1:])),
            "ms_mean": float(np.mean(ms[v][1:])),
            "moved": moved,
            "frames": len(affines[v]),
            "diff_median": float(np.median(diff)),
            "diff_max": float(diff.max()),
        }
        if truth is not None:
            err = np.abs(affines[v][1:, 0, 2] - truth)
            row["err_median"], row["err_max"] = float(np.median(err)), float(err.max())
        rows.append(row)
        extra = f" err {row['err_median']:.2f}/{row['err_max']:.2f}" if truth is not None else ""
        print(
            f"{name:15s} {json.dumps(point):50s} {row['ms_median']:6.2f} / {row['ms_mean']:6.2f} ms"
            f"  moved {moved:3d}/{row['frames']}  diff {row['diff_median']:.2f}/"
            f"{row['diff_max']:.2f}{extra}",
            flush=True,
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", action="append", type=json.loads, help="JSON dict")
    parser.add_argument("--sequence", action="append", help="default: the moving cuts, the "
                        "static sequences and the synthetic pan (SYN-PAN)")  # fmt: skip
    parser.add_argument("--threads", type=int, default=1, help="OpenCV threads")
    parser.add_argument("--json", help="write the rows as JSON lines")
    args = parser.parse_args()
    import cv2

    cv2.setNumThreads(args.threads)
    variants = args.variant or [dict(c) for c in CANDIDATES]
    configs = [dataclasses.replace(CameraMotionConfig(), **v) for v in variants]
    rows = []
    for name in args.sequence or ["SYN-PAN", *MOVING, *STATIC]:
        frames = synthetic_frames() if name == "SYN-PAN" else sequence_frames(name)
        affines, ms, size = run(frames, configs)
        truth = synthetic_truth() if name == "SYN-PAN" else None
        rows += report(name, variants, affines, ms, size, truth)
    if args.json:
        with open(args.json, "w") as out:
            out.writelines(json.dumps(r) + "\n" for r in rows)


if __name__ == "__main__":
    main()
