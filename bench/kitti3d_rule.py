"""Issue #26: the unknown-detector rule's score quantiles, chosen on the training sequences.

    python bench/kitti3d_rule.py [--root ../shared/data/KITTI-tracking]

For every detector with a folder under ``det/`` named in :data:`DETECTORS`, the generic
preset with score cuts at the :data:`HIGH` x :data:`LOW` quantiles of that detector's training
scores is scored per training sequence (the ten outside val); the pair with the best mean
rank over all (detector, sequence) columns is the rule (``presets.HIGH_QUANTILE`` /
``LOW_QUANTILE``). Prints combined training HOTA per detector and the mean ranks.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

import kitti3d as kb
from paths import data_root
from polycepta.io.kitti3d import read_detections_3d, read_seqmap
from polycepta.tracking3d.config3d import Tracker3DConfig
from polycepta.tracking3d.presets import GENERIC, load_preset

DETECTORS = ("pointrcnn", "pvrcnn", "virconv", "second_iou")
HIGH = (0.3, 0.4, 0.5)
LOW = (0.1, 0.2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, default=data_root() / "KITTI-tracking")
    parser.add_argument("--out", type=Path, default=Path("runs/k3r"))
    args = parser.parse_args()
    gt = args.root / "gt"
    val = read_seqmap(gt / "evaluate_tracking.seqmap.val")
    training = [n for n in read_seqmap(gt / "evaluate_tracking.seqmap.training") if n not in val]
    table: dict[str, dict[str, float]] = {}
    for detector in DETECTORS:
        runner = kb.Runner(args.root, detector, training, args.out)
        folder = args.root / "det" / detector
        scores = np.concatenate([read_detections_3d(folder / f"{n}.txt").score for n in training])
        for high in HIGH:
            for low in LOW:
                h, lo = np.quantile(scores, [high, low])
                cuts = {"high_score": h, "new_track_score": h, "low_score": lo}
                config = dataclasses.replace(
                    Tracker3DConfig(), **load_preset(GENERIC).settings, **cuts
                )
                per_seq = kb._per_sequence_hota(runner, config)
                label = f"high q{high:g} low q{low:g}"
                row = table.setdefault(label, {})
                row.update({f"{detector} {s}": v for s, v in per_seq.items() if s != "COMBINED"})
                print(f"{detector} {label}: HOTA {per_seq['COMBINED']:.2f}", flush=True)
    columns = list(next(iter(table.values())))
    for label, rank in sorted(kb.mean_rank(table, columns).items(), key=lambda kv: kv[1]):
        print(f"{label}: mean rank {rank:.2f}")


if __name__ == "__main__":
    main()
