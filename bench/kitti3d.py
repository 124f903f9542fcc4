"""3D tracking on KITTI: tune on the training sequences outside val, report on val.

    python bench/kitti3d.py [--root ../shared/data/KITTI-tracking] [--out runs/kitti3d]

For each detector (PointRCNN, PV-RCNN, VirConv) a small coordinate-wise grid over the few
thresholds that matter (trajectory cost and its gate, score cuts, track life) is searched on
the ten training sequences that are not in the val seqmap (0, 2, 3, 4, 5, 7, 9, 11, 17, 20),
by TrackEval HOTA (car, Kitti2DBox). The chosen setting is then scored once on val, with
ablations (ego-motion compensation off; 2D RRC detections fused, the second setting), and the
tracker's own frame rate on val (the time in ``Tracker3D.update`` only). Prints markdown
tables and writes ``OUT/summary.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

from paths import data_root
from polycepta.eval.metrics import evaluate
from polycepta.io.kitti3d import read_seqmap
from polycepta.tracking3d.config3d import Fusion2DConfig, Tracker3DConfig
from polycepta.tracking3d.sequence3d import (
    load_sequence3d,
    prepare_frames,
    result_lines,
    track_frames,
    write_lines,
)
from polycepta.tracking3d.tracker3d import Tracker3D

DETECTORS = ("pointrcnn", "pvrcnn", "virconv")
REPORTED = ("HOTA", "DetA", "AssA", "MOTA", "IDF1", "IDSW", "FP", "FN")
# Stages of the coordinate-wise search: each tries its values with the best setting so far.
COSTS = [{"cost": "dist", "dist_gate": g} for g in (1.0, 1.5, 2.0, 3.0, 4.0)] + [
    {"cost": c, "iou_min": v} for c in ("iou_bev", "iou_3d") for v in (0.0, 0.1)
]
SCORES = [
    {"high_score": h, "new_track_score": h + d} for h in (0.0, 1.0, 2.0, 3.0) for d in (0.0, 2.0)
]
LIFE = [{"max_age": a, "min_hits": m} for a in (3, 5, 10, 20) for m in (1, 2, 3)]
FUSION2D = {
    "confirm only": {"keep_alive": False},
    "confirm + keep alive": {"output_kept": False},
    "confirm + keep alive + report kept": {},
}


class Runner:
    """Sequences of one detector loaded once; frames prepared once per view setting."""

    def __init__(self, root: Path, detector: str, names: list[str], out: Path):
        self.root, self.names, self.out = root, names, out
        det2d = root / "det2d" / "rrc" / "Car"
        self.seqs = {
            n: load_sequence3d(root, root / "det" / detector, n, det2d=det2d) for n in names
        }
        self._frames: dict[tuple, dict] = {}

    def frames(self, config: Tracker3DConfig, with_2d: bool):
        key = (config.ego_motion, with_2d, config.fusion2d.match_iou)
        if key not in self._frames:
            self._frames[key] = {}
            for name, seq in self.seqs.items():
                saved = seq.det2d
                seq.det2d = saved if with_2d else None
                self._frames[key][name] = prepare_frames(seq, config)
                seq.det2d = saved
        return self._frames[key]

    def score(self, config: Tracker3DConfig, with_2d: bool = False, full: bool = False):
        """-> (scores dict, tracker frames per second)."""
        seconds = frames = 0
        folder = self.out / "data"
        for name, (inputs, views) in self.frames(config, with_2d).items():
            outputs, spent = track_frames(Tracker3D(config), inputs)
            seconds, frames = seconds + spent, frames + len(inputs)
            write_lines(folder / f"{name}.txt", result_lines(self.seqs[name], outputs, views))
        labels = [self.root / "gt" / "label_02" / f"{n}.txt" for n in self.names]
        metrics = ("HOTA", "CLEAR", "Identity") if full else ("HOTA",)
        result = evaluate(labels, {"r": folder}, kitti=True, metrics=metrics)
        return result.combined("r"), frames / seconds


def tune(runner: Runner, log) -> tuple[Tracker3DConfig, dict]:
    """Coordinate-wise search over COSTS, SCORES, LIFE by training HOTA."""
    best = Tracker3DConfig()
    best_hota = runner.score(best)[0]["HOTA"]
    trials = {"default": best_hota}
    for stage in (COSTS, SCORES, LIFE):
        start = best
        for change in stage:
            config = dataclasses.replace(start, **change)
            hota = runner.score(config)[0]["HOTA"]
            trials[json.dumps(change)] = hota
            log(f"    {change}: HOTA {hota:.2f}")
            if hota > best_hota + 1e-9:
                best, best_hota = config, hota
    return best, trials


def changed_fields(config: Tracker3DConfig) -> dict:
    default = Tracker3DConfig()
    return {
        f.name: getattr(config, f.name)
        for f in dataclasses.fields(config)
        if f.name != "fusion2d" and getattr(config, f.name) != getattr(default, f.name)
    }


def row(name: str, scores: dict, fps: float | None = None) -> str:
    cells = [
        f"{scores[k]:.2f}" if isinstance(scores[k], float) else str(scores[k]) for k in REPORTED
    ]
    return f"| {name} | " + " | ".join(cells) + f" | {'' if fps is None else f'{fps:.0f}'} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", type=Path, default=data_root() / "KITTI-tracking")
    parser.add_argument("--out", type=Path, default=Path("runs/kitti3d"))
    parser.add_argument("--detectors", nargs="+", default=list(DETECTORS), choices=DETECTORS)
    args = parser.parse_args()
    gt = args.root / "gt"
    val = list(read_seqmap(gt / "evaluate_tracking.seqmap.val"))
    train = [n for n in read_seqmap(gt / "evaluate_tracking.seqmap.training") if n not in val]
    print(f"tuning sequences: {' '.join(train)}\nval sequences: {' '.join(val)}", flush=True)
    summary: dict = {"date": time.strftime("%Y-%m-%d"), "train": train, "val": val}
    table = ["| detector / setting | " + " | ".join(REPORTED) + " | tracker frames/s |"]
    table.append("|" + "---|" * (len(REPORTED) + 2))
    for detector in args.detectors:
        print(f"{detector}: tuning on training", flush=True)
        tuner = Runner(args.root, detector, train, args.out / detector / "train")
        best, trials = tune(tuner, lambda line: print(line, flush=True))
        fusion_train = {}
        for name, change in FUSION2D.items():
            config = dataclasses.replace(best, fusion2d=Fusion2DConfig(**change))
            fusion_train[name] = tuner.score(config, with_2d=True)[0]["HOTA"]
            print(f"    2D+3D {name}: HOTA {fusion_train[name]:.2f}", flush=True)
        fusion_name = max(fusion_train, key=fusion_train.get)
        fused = dataclasses.replace(best, fusion2d=Fusion2DConfig(**FUSION2D[fusion_name]))

        reporter = Runner(args.root, detector, val, args.out / detector / "val")
        rows = {
            "tuned (3D only)": reporter.score(best, full=True),
            "default config": reporter.score(Tracker3DConfig(), full=True),
            "ego-motion off": reporter.score(
                dataclasses.replace(best, ego_motion=False), full=True
            ),
            f"2D+3D ({fusion_name})": reporter.score(fused, with_2d=True, full=True),
        }
        for name, (scores, fps) in rows.items():
            table.append(row(f"{detector}: {name}", scores, fps))
        summary[detector] = {
            "tuned": changed_fields(best),
            "train_trials": trials,
            "train_fusion2d": fusion_train,
            "val": {name: {**s, "fps": fps} for name, (s, fps) in rows.items()},
        }
        print("\n".join(table), flush=True)
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    print("\n".join(table))


if __name__ == "__main__":
    main()
