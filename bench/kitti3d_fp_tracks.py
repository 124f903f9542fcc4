"""Where the false positives of ``bench/kitti3d_fp.py`` sit, box by box and track by track.

    python bench/kitti3d_fp.py --detector pointrcnn [--det2d] --out boxes.json
    python bench/kitti3d_fp_tracks.py boxes.json
    python bench/kitti3d_fp_tracks.py --projection   # labelled 2D boxes vs projected 3D ones

From the kept boxes of one run (training, TrackEval's removal applied, "fp" marked) it prints

* per box, true and false positives by the box's place in its track (1st, 2nd-3rd, 4th-6th,
  later reported frame) x 2D height, and x score: a cell with more false than true boxes is
  one a reporting rule could drop to gain MOTA;
* per track, by the share of its boxes an RRC box covers at IoU 0.5 (the camera's view);
* the share of its span a track is reported in, for mostly-false (> half FP) and other
  tracks;
* the box lengths of true positives and of false positives on trucks and misc objects.

``--projection`` projects every labelled car's 3D box with P2 and compares it with its
labelled 2D box (IoU, by truncation and occlusion), on the training sequences.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

import kitti3d as kb
from paths import data_root
from polycepta.boxes import iou_matrix
from polycepta.io.kitti3d import kitti_image_size, read_calibration
from polycepta.tracking3d.boxes import project_to_image

PLACES = ((1, "1st"), (3, "2nd-3rd"), (6, "4th-6th"), (10**9, "later"))
SCORES = ((3.0, "score <= 3"), (6.0, "score 3-6"), (np.inf, "score > 6"))
SHARES = (0.1, 0.3, 0.5, 0.7, 1.01)


def _label(value: float, bins) -> str:
    return next(name for top, name in bins if value <= top)


def tracks_of(boxes: list[dict]) -> dict[tuple, list[dict]]:
    """(sequence, track id) -> its kept boxes in frame order."""
    tracks = defaultdict(list)
    for box in boxes:
        tracks[(box["seq"], box["track"])].append(box)
    return {k: sorted(v, key=lambda b: b["frame"]) for k, v in tracks.items()}


def cells(tracks) -> Counter:
    """(place, height or score bin, fp) -> boxes."""
    count = Counter()
    for boxes in tracks.values():
        for i, box in enumerate(boxes):
            place = _label(i + 1, PLACES)
            count[(place, box["height"], box["fp"])] += 1
            count[(place, _label(box["score"], SCORES), box["fp"])] += 1
    return count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("boxes", type=Path, nargs="?", help="kitti3d_fp.py --out file")
    parser.add_argument("--root", type=Path, default=data_root() / "KITTI-tracking")
    parser.add_argument("--projection", action="store_true")
    args = parser.parse_args()
    if args.projection:
        projection(args.root)
        return
    tracks = tracks_of(json.loads(args.boxes.read_text()))
    count = cells(tracks)
    bins = sorted({k[1] for k in count})
    for place in (name for _, name in PLACES):
        row = {b: (count[(place, b, False)], count[(place, b, True)]) for b in bins}
        print(f"{place} reported frame, (TP, FP):", row)
    print("tracks by the share of their boxes an RRC box covers (tracks, TP, FP):")
    for low, high in zip((0.0, *SHARES[:-1]), SHARES, strict=True):
        chosen = [
            b
            for b in tracks.values()
            if low <= np.mean([x["camera"][:2] == "an" for x in b]) < high
        ]
        fp = sum(x["fp"] for b in chosen for x in b)
        print(f"  {low:.1f}-{min(high, 1):.1f}: {len(chosen)}, {sum(map(len, chosen)) - fp}, {fp}")
    fill = defaultdict(list)
    for b in tracks.values():
        span = b[-1]["frame"] - b[0]["frame"] + 1
        fill[np.mean([x["fp"] for x in b]) > 0.5].append(len(b) / span)
    print(
        "reported share of the span, median: mostly-FP tracks "
        f"{np.median(fill[True]):.2f}, others {np.median(fill[False]):.2f}"
    )
    lengths = defaultdict(list)
    for b in tracks.values():
        for x in b:
            kind = "TP" if not x["fp"] else x["under"].split(" at ")[0]
            lengths[kind].append(x["box_length"])
    for kind in ("TP", "Truck", "Misc"):
        if lengths[kind]:
            q = np.percentile(lengths[kind], [10, 50, 90]).round(2).tolist()
            print(f"box length of {kind} boxes, 10/50/90th percentile: {q} m")


def projection(root: Path) -> None:
    """Labelled cars' projected 3D boxes against their labelled 2D boxes (training)."""
    ious = defaultdict(list)
    for name in kb.training_sequences(root):
        calib = read_calibration(root / "calib" / f"{name}.txt")
        rows = [
            r.split() for r in (root / "gt" / "label_02" / f"{name}.txt").read_text().splitlines()
        ]
        rows = [r for r in rows if r[2] == "Car"]
        if not rows:
            continue
        h, w, length, x, y, z, ry = np.array([[float(v) for v in r[10:17]] for r in rows]).T
        box, valid = project_to_image(
            np.stack([x, y, z, length, w, h, ry], 1), calib.P2, kitti_image_size(name)
        )
        label = np.array([[float(v) for v in r[6:10]] for r in rows])
        for i in np.flatnonzero(valid):
            key = "untruncated" if float(rows[i][3]) == 0 else "truncated"
            ious[key].append(iou_matrix(box[i][None], label[i][None])[0, 0])
    for key, v in ious.items():
        q = np.percentile(v, [5, 25, 50]).round(3).tolist()
        print(f"{key} cars: {len(v)} boxes, IoU 5/25/50th percentile {q}")


if __name__ == "__main__":
    main()
