"""Why a 3D tracker's boxes are false positives under TrackEval's Kitti2DBox (car), training only.

    python bench/kitti3d_fp.py --detector pointrcnn [--det2d] [--settings JSON] [--out BOXES.json]

Tracks the ten training sequences outside val with the detector's preset, then follows
TrackEval's Kitti2DBox preprocessing step by step (trackeval 1.3.0,
``datasets/kitti_2d_box.py``): a Hungarian match at IoU >= 0.5 against cars and vans removes
the result boxes matched to a van or to a truncated (> 0) or heavily occluded (> 2) car;
of the unmatched boxes, those <= 25 px high or more than half inside a DontCare region are
removed; the rest meet CLEAR's matching (IoU >= 0.5, a previous match kept first). Each
remaining unmatched box is a false positive, and is counted by its depth, its 2D height,
whether it touches the image border, its track's length, its best IoU with any labelled
object (by class, truncated and occluded cars apart) and its largest overlap (IoA) with a
DontCare region, and whether a camera detection (RRC, any score) covers it at IoU >= 0.5.
With ``--out`` every box left after the removal is written with its categories and "fp".
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

import kitti3d as kb
from kitti3d_losses import _boxes, _frames
from paths import data_root
from polycepta.boxes import iou_matrix
from polycepta.eval.metrics import evaluate
from polycepta.io.kitti3d import kitti_image_size, read_detections_2d
from polycepta.tracking.assignment import linear_assignment
from polycepta.tracking3d.config3d import Fusion2DConfig, Tracker3DConfig
from polycepta.tracking3d.presets import load_preset
from polycepta.tracking3d.sequence3d import load_sequence3d, run_sequence, write_lines
from polycepta.tracking3d.tracker3d import Tracker3D

MATCH, MIN_HEIGHT, IGNORE_IOA = 0.5, 25.0, 0.5
DEPTHS, HEIGHTS, LENGTHS = (10, 20, 30, 40, 50, 1e9), (40, 60, 100, 1e9), (10, 20, 50, 1e9)


def ioa(boxes: np.ndarray, regions: np.ndarray) -> np.ndarray:
    """(n, 4), (m, 4) -> (n, m) intersection over the area of each box of ``boxes``."""
    lo = np.maximum(boxes[:, None, :2], regions[None, :, :2])
    hi = np.minimum(boxes[:, None, 2:], regions[None, :, 2:])
    inter = np.prod(np.clip(hi - lo, 0, None), axis=2)
    return inter / np.prod(boxes[:, 2:] - boxes[:, :2], axis=1)[:, None]


def _bin(value: float, tops: tuple, unit: str) -> str:
    for i, top in enumerate(tops):
        if value <= top:
            low = tops[i - 1] if i else 0
            return f"{low}-{top:g} {unit}" if top < 1e9 else f"> {low} {unit}"
    raise ValueError(value)


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return iou_matrix(a, b) if len(a) and len(b) else np.zeros((len(a), len(b)))


def preprocess(results, labels):
    """TrackEval's removal for one frame -> (kept result indices, scored car rows)."""
    cand = [r for r in labels if r[2] in ("Car", "Van")]
    boxes, gt = _boxes(results), _boxes(cand)
    matches, _, _ = linear_assignment(1.0 - _iou(gt, boxes), 1.0 - MATCH)
    removed = set()
    for g, j in matches:
        row = cand[g]
        if row[2] == "Van" or float(row[3]) > 0 or int(row[4]) > 2:
            removed.add(int(j))
    unmatched = np.setdiff1d(np.arange(len(boxes)), matches[:, 1])
    care = _boxes([r for r in labels if r[2] == "DontCare"])
    for j in unmatched:
        inside = len(care) and ioa(boxes[j][None], care).max() > IGNORE_IOA
        if boxes[j, 3] - boxes[j, 1] <= MIN_HEIGHT or inside:
            removed.add(int(j))
    keep = [j for j in range(len(boxes)) if j not in removed]
    cars = [r for r in labels if r[2] == "Car" and float(r[3]) <= 0 and int(r[4]) <= 2]
    return keep, cars


def clear_fp(results, cars, previous: dict) -> list[int]:
    """CLEAR's matching of one frame (a car's previous track first) -> unmatched result
    indices (the false positives); ``previous`` (car id -> track id) is updated."""
    iou = _iou(_boxes(cars), _boxes(results))
    bonus = np.array([[previous.get(c[1]) == r[1] for r in results] for c in cars], float).reshape(
        iou.shape
    )
    score = np.where(iou >= MATCH, iou + 1000.0 * bonus, 0.0)
    matches, _, _ = linear_assignment(-score, -1e-9) if score.size else (np.zeros((0, 2), int),) * 3
    previous.clear()  # TrackEval keeps the previous frame's matches only
    for g, j in matches:
        previous[cars[g][1]] = results[j][1]
    return [j for j in range(len(results)) if j not in set(matches[:, 1].tolist())]


def describe(row, labels, length: Counter, size, camera: np.ndarray) -> dict[str, str]:
    """The categories of one result ``row`` (a split result line); camera: (k, 4) the
    frame's RRC boxes."""
    box = _boxes([row])
    seen = len(camera) and _iou(box, camera).max() >= MATCH
    width = size[0]
    kinds = {}
    for r in labels:
        if r[2] == "DontCare":
            continue
        kind = r[2]
        if kind == "Car":
            kind = (
                "Car truncated" if float(r[3]) > 0 else "Car occluded 3" if int(r[4]) > 2 else "Car"
            )
        kinds[kind] = max(kinds.get(kind, 0.0), float(_iou(box, _boxes([r]))[0, 0]))
    best = max(kinds.items(), key=lambda kv: kv[1], default=("none", 0.0))
    band = "0.3-0.5" if best[1] < MATCH else ">= 0.5"
    under = "nothing at IoU >= 0.3" if best[1] < 0.3 else f"{best[0]} at IoU {band}"
    care = _boxes([r for r in labels if r[2] == "DontCare"])
    care_ioa = float(ioa(box, care).max()) if len(care) else 0.0
    border = box[0, 0] <= 1.0 or box[0, 2] >= width - 2.0
    return {
        "depth": _bin(float(row[15]), DEPTHS, "m"),
        "height": _bin(float(box[0, 3] - box[0, 1]), HEIGHTS, "px"),
        "border": "touches the image border" if border else "inside the image",
        "length": _bin(length[row[1]], LENGTHS, "frames"),
        "under": under,
        "dontcare": "DontCare IoA > 0" if care_ioa > 0 else "no DontCare overlap",
        "dontcare_ioa": f"DontCare IoA {min(int(care_ioa * 5), 4) / 5:.1f}+",
        "camera": "an RRC box at IoU >= 0.5" if seen else "no RRC box",
        "frame": int(row[0]),
        "track": int(row[1]),
        "box_length": float(row[12]),
        "score": float(row[17]),
    }


def sequence_boxes(lines: list[str], label_lines: list[str], size, det2d) -> list[dict]:
    """Every result box left after TrackEval's removal, with its categories and "fp";
    det2d: the sequence's RRC detections (frame (n,), boxes (n, 4), score (n,))."""
    results, labels = _frames(lines), _frames(label_lines)
    length = Counter(line.split()[1] for line in lines)
    previous: dict = {}
    out = []
    for f in sorted(set(results) | set(labels)):
        rows, lab = results.get(f, []), labels.get(f, [])
        keep, cars = preprocess(rows, lab)
        kept = [rows[j] for j in keep]
        fp = set(clear_fp(kept, cars, previous))
        camera = det2d[1][det2d[0] == f]
        for j, row in enumerate(kept):
            out.append(dict(describe(row, lab, length, size, camera), fp=j in fp))
    return out


SCORES = ("HOTA", "DetA", "AssA", "MOTA", "FP", "FN", "IDSW")
CATEGORIES = ("depth", "height", "border", "length", "under", "dontcare_ioa", "camera", "seq")


def config_of(detector: str, det2d: bool, settings: dict) -> Tracker3DConfig:
    """The detector's preset (its 2D+3D settings with ``det2d``) with ``settings`` over it
    (Tracker3DConfig fields; "fusion2d": Fusion2DConfig fields)."""
    preset = load_preset(detector)
    settings = dict(settings)
    fusion = dataclasses.replace(
        Fusion2DConfig(), **(preset.fusion2d | settings.pop("fusion2d", {}))
    )
    changes = preset.settings | (preset.with_det2d if det2d else {}) | settings
    return dataclasses.replace(Tracker3DConfig(), fusion2d=fusion, **changes)


def training_boxes(root: Path, detector: str, config: Tracker3DConfig, det2d: bool):
    """Every kept result box of the ten training sequences (see :func:`sequence_boxes`) and
    TrackEval's combined scores of the run."""
    rrc = root / "det2d" / "rrc" / "Car"
    boxes, names = [], kb.training_sequences(root)
    with tempfile.TemporaryDirectory() as folder:
        for name in names:
            det = rrc if det2d else None
            seq = load_sequence3d(root, root / "det" / detector, name, det2d=det)
            lines, _, _ = run_sequence(seq, Tracker3D(config))
            write_lines(Path(folder) / f"{name}.txt", lines)
            labels = (root / "gt" / "label_02" / f"{name}.txt").read_text().splitlines()
            camera = read_detections_2d(rrc / f"{name}.txt")
            found = sequence_boxes(lines, labels, kitti_image_size(name), camera)
            boxes += [dict(d, seq=name) for d in found]
        gt = [root / "gt" / "label_02" / f"{n}.txt" for n in names]
        result = evaluate(gt, {"r": Path(folder)}, kitti=True, metrics=("HOTA", "CLEAR"))
    return boxes, result.combined("r")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, default=data_root() / "KITTI-tracking")
    parser.add_argument("--detector", required=True)
    parser.add_argument("--det2d", action="store_true", help="fuse the RRC car detections")
    parser.add_argument(
        "--settings",
        action="append",
        default=[],
        help='changes over the preset as JSON (Tracker3DConfig fields, "fusion2d": {...}); '
        "repeat to compare settings side by side (none: the preset)",
    )
    parser.add_argument("--out", type=Path, help="write every kept box of the first setting")
    args = parser.parse_args()
    columns, scores = [], []
    for text in args.settings or ["{}"]:
        config = config_of(args.detector, args.det2d, json.loads(text))
        boxes, score = training_boxes(args.root, args.detector, config, args.det2d)
        if args.out and not columns:
            args.out.write_text(json.dumps(boxes))
        columns.append([d for d in boxes if d["fp"]])
        scores.append(score)
    print(f"| category | {' | '.join(args.settings or ['preset'])} |")
    print("|---|" + "---|" * len(columns))
    for key in SCORES:
        print(f"| TrackEval {key} | {' | '.join(f'{s[key]:.2f}' for s in scores)} |")
    print(f"| false positives (this replay) | {' | '.join(str(len(c)) for c in columns)} |")
    for key in CATEGORIES:
        counts = [Counter(d[key] for d in c) for c in columns]
        for value in sorted(set().union(*counts)):
            print(f"| {key}: {value} | {' | '.join(str(c[value]) for c in counts)} |")


if __name__ == "__main__":
    main()
