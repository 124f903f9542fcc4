"""3D tracking on KITTI: tune on the training sequences outside val, report on val.

    python bench/kitti3d.py [--root ../shared/data/KITTI-tracking] [--out runs/kitti3d]

For each detector (PointRCNN, PV-RCNN, VirConv) a setting is chosen on the ten training
sequences that are not in the val seqmap (0, 2, 3, 4, 5, 7, 9, 11, 17, 20) by TrackEval HOTA
(car, Kitti2DBox), then scored once on val, with ablations (ego-motion compensation off; 2D
RRC detections fused, the second setting), and the tracker's own frame rate on val (the time
in ``Tracker3D.update`` only). Prints markdown tables and writes ``OUT/summary.json``.

Protocols (``--protocol``):
    robust (default): one joint grid over four coarse knobs (:data:`GRID`: Kalman smoothing,
        trajectory cost and gate, score cut, low-score floor), every point scored per training
        sequence; the chosen point is the one with the best *mean rank* over the sequences
        (each sequence ranks the points by its own HOTA, ties share a rank), not the best
        combined HOTA: one volatile sequence (0004 moves by +-7 HOTA with the gate) cannot
        carry the choice. Leave-one-sequence-out within the ten training sequences measures
        how each selection rule generalises: for each held-out sequence the rule chooses on
        the other nine and the held-out sequence's HOTA is recorded (printed per rule).
    coordinate: the first protocol, a coordinate-wise search over cost/gate, score cuts and
        track life, keeping any change that raises combined training HOTA (it over-fitted:
        its settings lost to the defaults on val for PointRCNN and PV-RCNN).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import time
from pathlib import Path

import numpy as np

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
# The robust protocol's joint grid: knob -> labelled levels (each a set of config changes).
GRID = {
    "motion": {
        "default": {},
        "smooth": {"measurement_position_std": 0.6, "process_velocity_std": 0.1},
        "smoother": {"measurement_position_std": 1.0, "process_velocity_std": 0.05},
    },
    "cost": {
        "dist 1.5": {"cost": "dist", "dist_gate": 1.5},
        "dist 2": {"cost": "dist", "dist_gate": 2.0},
        "giou_3d 0": {"cost": "giou_3d", "giou_min": 0.0},
    },
    "score": {f"high {h:g}": {"high_score": h, "new_track_score": h} for h in (1.0, 2.0, 3.0)},
    "low": {f"low {v:g}": {"low_score": v} for v in (-2.5, -1.0)},
}
# The robust protocol's second stage: single changes tried from the chosen grid point, kept by
# the same rule (mean rank among the current point and the candidates), at most two rounds.
REFINE = {
    "max_age 20": {"max_age": 20},
    "yaw std 0.1": {"measurement_yaw_std": 0.1},
    "size std 0.05": {"measurement_size_std": 0.05},
    "min_hits 1": {"min_hits": 1},
    "min_hits 3": {"min_hits": 3},
}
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

    def score(
        self,
        config: Tracker3DConfig,
        with_2d: bool = False,
        full: bool = False,
        per_sequence: bool = False,
    ):
        """-> (scores dict, tracker frames per second); with ``per_sequence`` the scores
        dict holds every sequence's columns and COMBINED's."""
        seconds = frames = 0
        folder = self.out / "data"
        for name, (inputs, views) in self.frames(config, with_2d).items():
            outputs, spent = track_frames(Tracker3D(config), inputs)
            seconds, frames = seconds + spent, frames + len(inputs)
            write_lines(folder / f"{name}.txt", result_lines(self.seqs[name], outputs, views))
        labels = [self.root / "gt" / "label_02" / f"{n}.txt" for n in self.names]
        metrics = ("HOTA", "CLEAR", "Identity") if full else ("HOTA",)
        result = evaluate(labels, {"r": folder}, kitti=True, metrics=metrics)
        if per_sequence:
            return result.values["r"], frames / seconds
        return result.combined("r"), frames / seconds


def training_sequences(root: Path) -> list[str]:
    """The ten training sequences outside val (every choice is made on them only)."""
    gt = root / "gt"
    val = read_seqmap(gt / "evaluate_tracking.seqmap.val")
    return [n for n in read_seqmap(gt / "evaluate_tracking.seqmap.training") if n not in val]


def grid_points() -> dict[str, dict]:
    """Label ("smooth | dist 2 | high 2 | low -2.5") -> config changes, over all of GRID."""
    points = {}
    for levels in itertools.product(*(g.items() for g in GRID.values())):
        points[" | ".join(label for label, _ in levels)] = {
            k: v for _, change in levels for k, v in change.items()
        }
    return points


def mean_rank(table: dict[str, dict[str, float]], seqs: list[str]) -> dict[str, float]:
    """Point -> its mean rank over ``seqs`` (1 = best HOTA; tied points share the mean of
    their ranks, so a sequence where every point ties ranks nothing)."""
    names = list(table)
    hota = np.array([[table[n][s] for s in seqs] for n in names])  # (points, seqs)
    ranks = np.zeros_like(hota)
    for j in range(hota.shape[1]):
        column = np.round(-hota[:, j], 6)
        order = np.argsort(column, kind="stable")
        r = np.empty(len(names))
        r[order] = np.arange(1, len(names) + 1)
        for value in np.unique(column):  # ties: mean rank
            tied = column == value
            r[tied] = r[tied].mean()
        ranks[:, j] = r
    return dict(zip(names, ranks.mean(axis=1), strict=True))


RULES = {
    # selection rule: (table, training sequences) -> chosen point
    "best mean rank": lambda t, seqs: min(mean_rank(t, seqs).items(), key=lambda kv: kv[1])[0],
    "best mean HOTA": lambda t, seqs: max(t, key=lambda n: np.mean([t[n][s] for s in seqs])),
}


def leave_one_out(table: dict[str, dict[str, float]], seqs: list[str], default: str) -> dict:
    """Rule -> mean held-out HOTA gain over the default point, and the choices per fold."""
    out = {}
    for rule, choose in RULES.items():
        gains, picks = [], []
        for held in seqs:
            pick = choose(table, [s for s in seqs if s != held])
            gains.append(table[pick][held] - table[default][held])
            picks.append(pick)
        out[rule] = {"mean_gain": float(np.mean(gains)), "gains": gains, "picks": picks}
    return out


def _per_sequence_hota(runner: Runner, config: Tracker3DConfig) -> dict[str, float]:
    return {s: v["HOTA"] for s, v in runner.score(config, per_sequence=True)[0].items()}


def refine(runner: Runner, start: dict, table0: dict[str, float], log) -> tuple[dict, list]:
    """The second stage: REFINE's single changes from ``start`` (config changes) whose
    per-sequence HOTA is ``table0``; -> (final changes, [(round, adopted label)])."""
    current, scores, adopted = dict(start), {"current": table0}, []
    left = dict(REFINE)
    for round_ in (1, 2):
        candidates = {"current": scores["current"]}
        for label, change in left.items():
            config = dataclasses.replace(Tracker3DConfig(), **{**current, **change})
            candidates[label] = _per_sequence_hota(runner, config)
            log(f"    refine {round_}: + {label}: HOTA {candidates[label]['COMBINED']:.2f}")
        pick = RULES["best mean rank"](candidates, runner.names)
        if pick == "current":
            break
        current |= left.pop(pick)
        scores = {"current": candidates[pick]}
        adopted.append((round_, pick))
    return current, adopted


def tune_robust(runner: Runner, log, reuse: dict | None = None) -> tuple[Tracker3DConfig, dict]:
    """The robust protocol (module doc): the joint grid chosen by mean rank, then REFINE.
    ``reuse``: the grid's per-sequence HOTA from an earlier run (same points), not rescored."""
    points = grid_points()
    if reuse is not None and set(reuse) == set(points):
        table = reuse
        log("    grid: reused from an earlier summary")
    else:
        table = {}
        for label, change in points.items():
            table[label] = _per_sequence_hota(
                runner, dataclasses.replace(Tracker3DConfig(), **change)
            )
            log(f"    {label}: HOTA {table[label]['COMBINED']:.2f}")
    seqs = runner.names
    ranks = mean_rank(table, seqs)
    chosen = RULES["best mean rank"](table, seqs)
    default = "default | dist 2 | high 2 | low -2.5"
    loo = leave_one_out(table, seqs, default)
    for rule, r in loo.items():
        log(f"    leave-one-sequence-out, {rule}: held-out HOTA {r['mean_gain']:+.2f} vs default")
    giou = [n for n in table if "giou" in n]
    giou_best = min(giou, key=ranks.get)
    train_hota = table[chosen]["COMBINED"]
    log(f"    chosen: {chosen} (mean rank {ranks[chosen]:.1f}, training HOTA {train_hota:.2f})")
    final, adopted = refine(runner, points[chosen], table[chosen], log)
    log(f"    refined: {adopted or 'no change'}")
    trials = {
        "grid": table,
        "mean_rank": ranks,
        "chosen": chosen,
        "leave_one_out": loo,
        "best_giou": giou_best,
        "refine_adopted": adopted,
    }
    return dataclasses.replace(Tracker3DConfig(), **final), trials


def tune_coordinate(runner: Runner, log) -> tuple[Tracker3DConfig, dict]:
    """The first protocol: coordinate-wise search over COSTS, SCORES, LIFE by training HOTA."""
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
    parser.add_argument("--protocol", default="robust", choices=("robust", "coordinate"))
    parser.add_argument(
        "--reuse-grid",
        type=Path,
        nargs="*",
        default=[],
        help="summary.json files of earlier robust runs whose grid scores are reused",
    )
    args = parser.parse_args()
    reused: dict = {}
    for path in args.reuse_grid:
        for name, entry in json.loads(path.read_text()).items():
            if name in DETECTORS and "grid" in entry.get("train_trials", {}):
                reused[name] = entry["train_trials"]["grid"]
    gt = args.root / "gt"
    val = list(read_seqmap(gt / "evaluate_tracking.seqmap.val"))
    train = training_sequences(args.root)
    print(f"tuning sequences: {' '.join(train)}\nval sequences: {' '.join(val)}", flush=True)
    summary: dict = {
        "date": time.strftime("%Y-%m-%d"),
        "protocol": args.protocol,
        "train": train,
        "val": val,
    }
    table = ["| detector / setting | " + " | ".join(REPORTED) + " | tracker frames/s |"]
    table.append("|" + "---|" * (len(REPORTED) + 2))
    for detector in args.detectors:
        print(f"{detector}: tuning on training", flush=True)
        tuner = Runner(args.root, detector, train, args.out / detector / "train")
        log = lambda line: print(line, flush=True)  # noqa: E731
        if args.protocol == "robust":
            best, trials = tune_robust(tuner, log, reused.get(detector))
        else:
            best, trials = tune_coordinate(tuner, log)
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
        }
        if args.protocol == "robust":
            for kind, label in (
                ("grid point", trials["chosen"]),
                ("GIoU point", trials["best_giou"]),
            ):
                config = dataclasses.replace(Tracker3DConfig(), **grid_points()[label])
                if config != best:
                    rows[f"best {kind} ({label})"] = reporter.score(config, full=True)
        rows |= {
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
