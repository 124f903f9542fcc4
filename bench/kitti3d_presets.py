"""Issue #26: the per-detector presets (``track3d --preset NAME``), chosen on training.

    python bench/kitti3d_presets.py [--root ../shared/data/KITTI-tracking] [--out runs/k3p]
        [--detectors pointrcnn pvrcnn virconv second_iou] [--val]

Each detector starts from its setting before this search (:func:`start_settings`: the
package's preset file as issue #17 left it; SECOND-IoU, new, from the generic preset with the
unknown-detector score rule applied to its training scores). Rounds of
``kitti3d_options.search`` (the robust rule: best mean rank of per-sequence HOTA over the ten
training sequences outside val, adopted only when the leave-one-sequence-out check gains)
over :func:`preset_candidates`: round 1 the whole-sequence ghost-track removal (``min_hits``
1, evidence threshold, score weight, score cut), then finer steps around the pick. The
chosen settings are written to ``OUT/presets/NAME.json`` (copy them into
``src/polycepta/tracking3d/presets/`` by hand); with ``--val`` each final setting is scored
once on val, 3D only and 2D+3D (RRC), with the tracker's frame rate.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

import kitti3d as kb
import kitti3d_options as ko
from paths import data_root
from polycepta.io.kitti3d import read_detections_3d, read_seqmap
from polycepta.tracking3d.config3d import Fusion2DConfig, Tracker3DConfig
from polycepta.tracking3d.presets import GENERIC, PRESET_DIR, load_preset, score_rule

DETECTORS = ("pointrcnn", "pvrcnn", "virconv", "second_iou")
# Small on purpose (the machine is shared; about 11 points a detector): a first look on
# PointRCNN's training sequences (evidence 5 / 10 / 15 / 20 / 25 / 40, weight 0 / 0.25 / 1)
# put the peak near 20 with weight 0.25; the gate and max_age were searched by issue #17.
ROUNDS = 2
EVIDENCE = (15.0, 25.0)  # min_track_evidence levels of round 1 (about matched frames)
PER_LOGIT = (0.25,)
HIGH_STEPS = (0.0, -1.0)  # score cut steps of round 1 (logits from the current cut)
FINE_FACTORS = (0.75, 1.33)  # evidence threshold steps after round 1
LOW_STEPS = (-0.5, 0.5)
# The round that counts MOTA too (--mota-round): score cut steps (logits) and evidence levels.
MOTA_HIGH_STEPS = (0.0, 0.5, 1.0, 2.0)
MOTA_EVIDENCE = (15.0, 25.0, 40.0)
# The 2D+3D choice made after the 3D one ("current" = the default fusion).
FUSION_OPTIONS = {"current": {}, "confirming box": {"output_confirming_box": True}}


def start_settings(root: Path, detector: str, training: list[str]) -> dict:
    """The detector's setting before this search (Tracker3DConfig changes)."""
    if detector != "second_iou":
        return load_preset(detector).settings
    scores = [read_detections_3d(root / "det" / detector / f"{n}.txt").score for n in training]
    return load_preset(GENERIC).settings | score_rule(np.concatenate(scores))


def preset_candidates(c: Tracker3DConfig) -> dict[str, dict[str, dict]]:
    """Option group -> label -> config changes from the current config ``c``."""
    ghost = {}
    for evidence in EVIDENCE:
        for per_logit in PER_LOGIT:
            for step in HIGH_STEPS:
                high = c.high_score + step
                if high < c.low_score:
                    continue
                ghost[f"ghost {evidence:g} w{per_logit:g} high {high:g}"] = {
                    "min_hits": 1,
                    "min_track_evidence": evidence,
                    "evidence_per_logit": per_logit,
                    "high_score": high,
                    "new_track_score": high,
                }
    groups = {"ghost": ghost, "low": {}, "high": {}}
    if c.min_track_evidence > 0:
        groups["evidence"] = {
            f"evidence {c.min_track_evidence * f:.3g}": {
                "min_track_evidence": c.min_track_evidence * f
            }
            for f in FINE_FACTORS
        }
    for step in LOW_STEPS:
        if c.low_score + step < c.high_score:
            groups["low"][f"low {c.low_score + step:g}"] = {"low_score": c.low_score + step}
        high = c.high_score + step
        if high > c.low_score:
            groups["high"][f"high {high:g}"] = {"high_score": high, "new_track_score": high}
    return {g: options for g, options in groups.items() if options}


def fusion_choice(runner: kb.Runner, changes: dict) -> dict:
    """The 2D+3D options of a chosen 3D setting: the default fusion against reporting the
    confirming camera box (``output_confirming_box``), per training sequence, by the same
    rule (best mean rank, adopted only when the leave-one-sequence-out check gains)."""
    config = dataclasses.replace(Tracker3DConfig(), **changes)
    table = {}
    for label, fusion in FUSION_OPTIONS.items():
        fused = dataclasses.replace(config, fusion2d=Fusion2DConfig(**fusion))
        scores = runner.score(fused, with_2d=True, per_sequence=True)[0]
        table[label] = {s: v["HOTA"] for s, v in scores.items()}
    record = ko.choose(table, runner.names)
    record["table"] = table
    record["fusion2d"] = FUSION_OPTIONS[record["pick"]] if record["adopted"] else {}
    return record


def mixed_score(runner: kb.Runner, config: Tracker3DConfig, with_2d: bool) -> dict:
    """Sequence (and COMBINED) -> the mean of its HOTA and MOTA: the paper reports both."""
    scores = runner.score(config, with_2d=with_2d, full=True, per_sequence=True)[0]
    return {s: (v["HOTA"] + v["MOTA"]) / 2 for s, v in scores.items()}


def mota_round(runner: kb.Runner, preset: dict, with_2d: bool, log) -> dict:
    """A round that also counts MOTA: from the preset's setting (3D only, or 2D+3D with its
    fusion options), a stricter score cut and evidence threshold (:data:`MOTA_HIGH_STEPS` x
    :data:`MOTA_EVIDENCE`), chosen by the robust rule on the per-sequence mean of HOTA and
    MOTA -> the round's record ("changes": the adopted Tracker3DConfig changes, {} if none)."""
    base = dataclasses.replace(Tracker3DConfig(), **preset["settings"])
    if with_2d:
        base = dataclasses.replace(base, fusion2d=Fusion2DConfig(**preset.get("fusion2d", {})))
    options = {}
    for step in MOTA_HIGH_STEPS:
        for evidence in MOTA_EVIDENCE:
            change = {"min_track_evidence": evidence}
            if step:
                high = base.high_score + step
                change |= {"high_score": high, "new_track_score": high}
            label = (
                "current"
                if change == {"min_track_evidence": base.min_track_evidence}
                else (f"high {base.high_score + step:g} evidence {evidence:g}")
            )
            options[label] = change
    table = {}
    for label, change in options.items():
        table[label] = mixed_score(runner, dataclasses.replace(base, **change), with_2d)
        mixed = table[label]["COMBINED"]
        log(f"    {'2D+3D' if with_2d else '3D'} {label}: (HOTA + MOTA) / 2 {mixed:.2f}")
    record = ko.choose(table, runner.names)
    record["table"] = table
    record["changes"] = options[record["pick"]] if record["adopted"] else {}
    return record


def preset_file(detector: str, changes: dict, fusion: dict | None = None) -> dict:
    """The preset JSON of a chosen setting (only fields that differ from the defaults)."""
    path = PRESET_DIR / f"{detector}.json"
    previous = json.loads(path.read_text()) if path.is_file() else {}
    previous = {"detector": detector, "folders": [detector]} | previous
    config = dataclasses.replace(Tracker3DConfig(), **changes)
    return {
        "detector": previous["detector"],
        "folders": previous["folders"],
        "chosen": "on the ten KITTI training sequences outside val (bench/kitti3d_presets.py, "
        "docs/kitti3d.md, issue #26)",
        "settings": kb.changed_fields(config),
    } | ({"fusion2d": fusion} if fusion else {})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, default=data_root() / "KITTI-tracking")
    parser.add_argument("--out", type=Path, default=Path("runs/k3p"))
    parser.add_argument("--detectors", nargs="+", default=list(DETECTORS), choices=DETECTORS)
    parser.add_argument("--rounds", type=int, default=ROUNDS)
    parser.add_argument("--val", action="store_true", help="score the final settings on val")
    parser.add_argument(
        "--mota-round",
        action="store_true",
        help="only the round that counts MOTA, from OUT/presets/NAME.json, 3D and 2D+3D; "
        "writes OUT/presets-mota/NAME.json",
    )
    parser.add_argument(
        "--fusion-only",
        action="store_true",
        help="only the 2D+3D choice, from the 3D settings of OUT/presets/NAME.json",
    )
    args = parser.parse_args()
    gt = args.root / "gt"
    val = read_seqmap(gt / "evaluate_tracking.seqmap.val")
    training = [n for n in read_seqmap(gt / "evaluate_tracking.seqmap.training") if n not in val]
    summary = {}
    for detector in args.detectors:

        def log(text: str, detector: str = detector, t0: float = time.time()) -> None:
            print(f"[{detector} {time.time() - t0:6.0f} s] {text}", flush=True)

        runner = kb.Runner(args.root, detector, training, args.out / detector / "train")
        written = args.out / "presets" / f"{detector}.json"
        if args.mota_round:
            preset = json.loads(written.read_text())
            rounds = {"3D": mota_round(runner, preset, False, log)}
            rounds["2D+3D"] = mota_round(runner, preset, True, log)
            for label, record in rounds.items():
                log(f"{label}: {record['pick']} held-out {record['held_out_gain']:+.2f}")
            settings_2d = preset["settings"] | rounds["2D+3D"]["changes"]
            preset["settings"] |= rounds["3D"]["changes"]
            with_2d = {k: v for k, v in settings_2d.items() if preset["settings"].get(k) != v}
            if with_2d:
                preset["with_det2d"] = with_2d
            folder = args.out / "presets-mota"
            folder.mkdir(parents=True, exist_ok=True)
            (folder / f"{detector}.json").write_text(json.dumps(preset, indent=2) + "\n")
            summary[detector] = rounds
            (args.out / "mota.json").write_text(json.dumps(summary, indent=1, default=str))
            continue
        if args.fusion_only:
            final = json.loads(written.read_text())["settings"]
            entry = {"final": final}
        else:
            start = start_settings(args.root, detector, training)
            final, records = ko.search(runner, start, log, args.rounds, make=preset_candidates)
            entry = {"start": start, "final": final, "rounds": records}
        entry["fusion"] = fusion_choice(runner, final)
        log(f"2D+3D: {json.dumps({k: entry['fusion'][k] for k in ('pick', 'held_out_gain')})}")
        preset = preset_file(detector, final, entry["fusion"]["fusion2d"])
        (args.out / "presets").mkdir(parents=True, exist_ok=True)
        written.write_text(json.dumps(preset, indent=2) + "\n")
        log(f"final: {json.dumps(preset['settings'])}")
        if args.val:
            folder = args.out / detector / "val"
            rows = ko.report_val(args.root, detector, val, folder, {"final": final})
            entry["val"] = rows
            for label, (scores, fps) in rows.items():
                values = " ".join(f"{k} {scores[k]}" for k in (*kb.REPORTED, "MT", "PT", "ML"))
                log(f"val {label}: {values} fps {fps:.0f}")
        summary[detector] = entry
        name = "fusion.json" if args.fusion_only else "summary.json"
        (args.out / name).write_text(json.dumps(summary, indent=1, default=str))


if __name__ == "__main__":
    main()
