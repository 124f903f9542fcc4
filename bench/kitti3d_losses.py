"""Where a 3D tracking setting loses MOTA on KITTI (car), on the training sequences only.

    python bench/kitti3d_losses.py --detector pointrcnn [--preset pointrcnn | --settings JSON]

Tracks every training sequence outside val, then matches the result boxes to the car labels
frame by frame (2D IoU >= 0.5, one-to-one, as CLEAR does) with an approximation of TrackEval's
Kitti2DBox filters (truncated > 0 or occluded > 2 cars and vans are ignored, unmatched boxes
mostly inside DontCare regions or <= 25 px high are dropped; the totals come within 1 % of
TrackEval's FP and FN). It sorts

* false positives by the length of the track they belong to and by what lies under them
  (another object class, a car at IoU 0.3-0.5, nothing labelled), and
* misses by their cause: no detection at IoU >= 0.5 at all (the detector's), a detection
  below the low score cut, a detection above it that no reported track carries (the
  tracker's), or a reported box at IoU 0.3-0.5 (placement).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections import Counter
from pathlib import Path

import numpy as np

from paths import data_root
from polycepta.boxes import iou_matrix
from polycepta.io.kitti3d import read_seqmap
from polycepta.tracking.assignment import linear_assignment
from polycepta.tracking3d.config3d import Tracker3DConfig
from polycepta.tracking3d.presets import load_preset
from polycepta.tracking3d.sequence3d import load_sequence3d, run_sequence
from polycepta.tracking3d.tracker3d import Tracker3D

MATCH_IOU, NEAR_IOU, MIN_HEIGHT = 0.5, 0.3, 25.0
LENGTHS = ((2, "1-2"), (5, "3-5"), (10, "6-10"), (20, "11-20"), (10**9, ">20"))


def _boxes(rows: list[list[str]]) -> np.ndarray:
    return np.array([[float(v) for v in r[6:10]] for r in rows]).reshape(-1, 4)


def _frames(lines: list[str]) -> dict[int, list[list[str]]]:
    out: dict[int, list[list[str]]] = {}
    for line in lines:
        fields = line.split()
        out.setdefault(int(fields[0]), []).append(fields)
    return out


def _inside_dont_care(box: np.ndarray, dont_care: np.ndarray) -> bool:
    if len(dont_care) == 0:
        return False
    lo, hi = np.maximum(box[:2], dont_care[:, :2]), np.minimum(box[2:], dont_care[:, 2:])
    inter = np.prod(np.clip(hi - lo, 0, None), axis=1)
    return bool((inter / np.prod(box[2:] - box[:2])).max() > 0.5)


def _what_is_under(box: np.ndarray, labels: list[list[str]]) -> str:
    iou = iou_matrix(box[None], _boxes(labels))[0] if labels else np.zeros(0)
    if len(iou) == 0 or iou.max() < NEAR_IOU:
        return "nothing labelled"
    kind = labels[int(iou.argmax())][2]
    return f"{kind} at IoU >= {MATCH_IOU}" if iou.max() >= MATCH_IOU else f"{kind} at IoU 0.3-0.5"


def frame_losses(results, labels, det_boxes, det_scores, low_score, length, counts) -> None:
    """Add one frame's matches to ``counts`` (Counters "tp", "fp_length", "fp_under", "fn").
    results / labels: KITTI rows (split fields) of the frame; det_boxes (n, 4) and
    det_scores (n,): the frame's detections; length: track id -> reported frames."""
    scored = [r for r in labels if r[2] == "Car" and float(r[3]) <= 0 and int(r[4]) <= 2]
    ignored = _boxes([r for r in labels if r[2] == "Van" or (r[2] == "Car" and r not in scored)])
    dont_care = _boxes([r for r in labels if r[2] == "DontCare"])
    cars, boxes = _boxes(scored), _boxes(results)
    iou = iou_matrix(cars, boxes) if len(cars) and len(boxes) else np.zeros((len(cars), 0))
    matches, _, _ = linear_assignment(1.0 - iou, 1.0 - MATCH_IOU)
    counts["tp"]["all"] += len(matches)
    for j in np.setdiff1d(np.arange(len(boxes)), matches[:, 1]):
        box = boxes[j]
        on_ignored = len(ignored) and iou_matrix(box[None], ignored).max() >= MATCH_IOU
        if box[3] - box[1] <= MIN_HEIGHT or on_ignored or _inside_dont_care(box, dont_care):
            continue
        frames = length[results[j][1]]
        counts["fp_length"][next(label for top, label in LENGTHS if frames <= top)] += 1
        counts["fp_under"][_what_is_under(box, labels)] += 1
    for i in np.setdiff1d(np.arange(len(cars)), matches[:, 0]):
        if iou.shape[1] and iou[i].max() >= NEAR_IOU:
            counts["fn"]["a reported box at IoU 0.3-0.5"] += 1
            continue
        hit = iou_matrix(cars[i][None], det_boxes)[0] >= MATCH_IOU if len(det_boxes) else []
        if not np.any(hit):
            counts["fn"]["no detection at IoU >= 0.5"] += 1
        elif det_scores[hit].max() > low_score:
            counts["fn"]["detected above the low cut, not reported"] += 1
        else:
            counts["fn"]["detected below the low cut"] += 1


def losses(root: Path, detector: str, config: Tracker3DConfig, names: list[str]) -> dict:
    counts = {k: Counter() for k in ("tp", "fp_length", "fp_under", "fn")}
    for name in names:
        seq = load_sequence3d(root, root / "det" / detector, name)
        lines, _, _ = run_sequence(seq, Tracker3D(config))
        results = _frames(lines)
        length = Counter(line.split()[1] for line in lines)
        labels = _frames((root / "gt" / "label_02" / f"{name}.txt").read_text().splitlines())
        for f in range(seq.length):
            rows = seq.det.rows_at(f)
            frame_losses(
                results.get(f, []),
                labels.get(f, []),
                seq.det.box2d[rows],
                seq.det.score[rows],
                config.low_score,
                length,
                counts,
            )
    return {k: dict(v) for k, v in counts.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, default=data_root() / "KITTI-tracking")
    parser.add_argument("--detector", required=True)
    parser.add_argument("--preset", help="a track3d preset (default: the detector's)")
    parser.add_argument("--settings", help="Tracker3DConfig changes as JSON, over the preset")
    args = parser.parse_args()
    changes = load_preset(args.preset or args.detector).settings
    changes |= json.loads(args.settings) if args.settings else {}
    config = dataclasses.replace(Tracker3DConfig(), **changes)
    gt = args.root / "gt"
    val = read_seqmap(gt / "evaluate_tracking.seqmap.val")
    names = [n for n in read_seqmap(gt / "evaluate_tracking.seqmap.training") if n not in val]
    print(json.dumps(losses(args.root, args.detector, config, names), indent=1))


if __name__ == "__main__":
    main()
