"""Issue #26, the false-positive round: ghost-track removal by gaps and by the camera.

    python bench/kitti3d_ghost_round.py [--root ../shared/data/KITTI-tracking] [--out runs/k3g]
        [--detectors pointrcnn pvrcnn virconv second_iou]

``bench/kitti3d_fp.py`` showed (training) that the presets' false positives lie mostly in
long tracks on unlabelled places that the detector keeps losing and finding again, and that
the camera detector (RRC) hardly ever sees them. From each preset this round tries, by the
rule of the MOTA round (per training sequence the mean of HOTA and MOTA, best mean rank,
adopted only when the leave-one-sequence-out check gains):

1. 3D only: ``evidence_per_missed_frame`` (:data:`PENALTIES`) with the preset's evidence
   threshold and with it lowered (:data:`EVIDENCE_FACTORS`; the penalty lowers every track's
   evidence). A pick goes into the preset's ``settings``.
2. 3D only: ``max_track_length`` (:data:`LENGTHS`; trucks and trailers boxed as cars); a pick
   goes into ``settings``.
3. 2D+3D, from the preset's 2D+3D setting with the 3D picks: ``fusion2d.min_confirmed_fraction``
   (:data:`CAMERA_SHARES`), each also without the gap penalty (a pick that drops the penalty
   goes into ``with_det2d``).
4. 2D+3D: the score cut of the MOTA round undone in steps (:data:`HIGH_STEPS`): with the
   camera removing the ghosts, a lower LiDAR cut may pay again.

Writes ``OUT/summary.json``; picks go into the preset files by hand.

``--generic``: the unknown-detector preset (score cuts from each detector's own training
scores, :func:`polycepta.tracking3d.presets.score_rule`) with and without the rules all four
detector rounds adopted (:data:`GENERIC_3D`, :data:`GENERIC_2D`), by the same rule over all
(detector, sequence) columns, as ``bench/kitti3d_rule.py`` chose the quantiles.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

import kitti3d as kb
import kitti3d_options as ko
from kitti3d_presets import DETECTORS, mixed_score
from paths import data_root
from polycepta.tracking3d.config3d import Fusion2DConfig, Tracker3DConfig
from polycepta.tracking3d.presets import load_preset

PENALTIES = (0.5, 1.0, 2.0, 3.0)  # evidence taken off per missed frame (a match adds >= 1)
EVIDENCE_FACTORS = (1.0, 0.75)  # of the preset's min_track_evidence
CAMERA_SHARES = (0.1, 0.2, 0.3, 0.5)  # of a track's 3D-matched frames confirmed by RRC
HIGH_STEPS = (-0.5, -1.0, -2.0)  # logits from the 2D+3D setting's high / new-track cut
LENGTHS = (4.8, 5.0, 5.5, 6.0)  # metres; 90 % of the true cars' boxes are under 4.4 m
# For the generic preset: what every detector's round adopted, at the value most adopted
# (gap 2 / evidence 11.25: three of four; camera share 0.1 without the gap: two of four, and
# the lowest share any adopted; the length rule only two of four, so left out).
GENERIC_3D = {
    "gap 2 evidence 11.25": {"evidence_per_missed_frame": 2.0, "min_track_evidence": 11.25}
}
GENERIC_2D = {
    "gap 2 evidence 11.25, camera 0.1 no gap": {
        "min_track_evidence": 11.25,
        "fusion2d": {"min_confirmed_fraction": 0.1},
    }
}


def preset_config(detector: str, with_2d: bool, changes: dict) -> Tracker3DConfig:
    """The preset's configuration (its 2D+3D settings when ``with_2d``) with ``changes``
    (Tracker3DConfig fields; "fusion2d" a dict of Fusion2DConfig fields)."""
    preset = load_preset(detector)
    changes = dict(changes)
    fusion = preset.fusion2d | changes.pop("fusion2d", {})
    fusion = fusion if with_2d else {}
    settings = preset.settings | changes.pop("settings", {})
    settings |= (preset.with_det2d if with_2d else {}) | changes
    return dataclasses.replace(Tracker3DConfig(), **settings, fusion2d=Fusion2DConfig(**fusion))


def gap_options(config: Tracker3DConfig) -> dict[str, dict]:
    options = {"current": {}}
    for penalty in PENALTIES:
        for factor in EVIDENCE_FACTORS:
            evidence = config.min_track_evidence * factor
            options[f"gap {penalty:g} evidence {evidence:g}"] = {
                "evidence_per_missed_frame": penalty,
                "min_track_evidence": evidence,
            }
    return options


def camera_options(config: Tracker3DConfig) -> dict[str, dict]:
    options = {"current": {}}
    for share in CAMERA_SHARES:
        options[f"camera {share:g}"] = {"fusion2d": {"min_confirmed_fraction": share}}
        if config.evidence_per_missed_frame > 0:
            options[f"camera {share:g} no gap"] = {
                "fusion2d": {"min_confirmed_fraction": share},
                "evidence_per_missed_frame": 0.0,
            }
    return options


def length_options(config: Tracker3DConfig) -> dict[str, dict]:
    return {"current": {}} | {f"length {v:g}": {"max_track_length": v} for v in LENGTHS}


def high_options(config: Tracker3DConfig) -> dict[str, dict]:
    options = {"current": {}}
    for step in HIGH_STEPS:
        high = config.high_score + step
        if high > config.low_score:
            options[f"high {high:g}"] = {"high_score": high, "new_track_score": high}
    return options


def _apply(config: Tracker3DConfig, change: dict) -> Tracker3DConfig:
    change = dict(change)
    fusion = dataclasses.replace(config.fusion2d, **change.pop("fusion2d", {}))
    return dataclasses.replace(config, **change, fusion2d=fusion)


def one_round(runner, config: Tracker3DConfig, options: dict, with_2d: bool, log) -> dict:
    """Score ``options`` (label -> change) from ``config`` -> the robust rule's record
    ("changes": the adopted change, {} if none)."""
    table = {}
    for label, change in options.items():
        table[label] = mixed_score(runner, _apply(config, change), with_2d)
        log(f"    {label}: (HOTA + MOTA) / 2 {table[label]['COMBINED']:.2f}")
    record = ko.choose(table, runner.names)
    record |= {"table": table, "changes": options[record["pick"]] if record["adopted"] else {}}
    log(
        f"  pick {record['pick']} (rank {record['rank']:.2f} vs current "
        f"{record['current_rank']:.2f}), held-out {record['held_out_gain']:+.2f}, "
        f"{'adopted' if record['adopted'] else 'kept current'}"
    )
    return record


def detector_rounds(runner, detector: str, log) -> dict:
    """The four rounds of one detector -> {"3d", "length", "camera", "high": records}."""
    log("3D only: gap penalty")
    start = preset_config(detector, False, {})
    gap = one_round(runner, start, gap_options(start), False, log)
    log("3D only: track length")
    start = _apply(start, gap["changes"])
    length = one_round(runner, start, length_options(start), False, log)
    fused = preset_config(detector, True, {"settings": gap["changes"] | length["changes"]})
    log("2D+3D: camera share")
    camera = one_round(runner, fused, camera_options(fused), True, log)
    fused = _apply(fused, camera["changes"])
    log("2D+3D: score cut")
    high = one_round(runner, fused, high_options(fused), True, log)
    return {"3d": gap, "length": length, "camera": camera, "high": high}


def generic_round(root: Path, out: Path, log) -> dict:
    """The generic preset's check over the four detectors -> {"3d", "2d": records}."""
    from polycepta.io.kitti3d import read_detections_3d
    from polycepta.tracking3d.presets import GENERIC, score_rule

    names = kb.training_sequences(root)
    preset = load_preset(GENERIC)
    records = {}
    for with_2d, options in ((False, GENERIC_3D), (True, GENERIC_2D)):
        table: dict[str, dict[str, float]] = {}
        for detector in DETECTORS:
            runner = kb.Runner(root, detector, names, out / f"generic-{detector}")
            folder = root / "det" / detector
            scores = [read_detections_3d(folder / f"{n}.txt").score for n in names]
            config = dataclasses.replace(
                Tracker3DConfig(),
                **preset.settings | score_rule(np.concatenate(scores)),
                fusion2d=Fusion2DConfig(**(preset.fusion2d if with_2d else {})),
            )
            for label, change in ({"current": {}} | options).items():
                scored = mixed_score(runner, _apply(config, change), with_2d)
                table.setdefault(label, {}).update(
                    {f"{detector} {q}": v for q, v in scored.items() if q != "COMBINED"}
                )
                log(
                    f"{'2D+3D' if with_2d else '3D'} {detector} {label}: (HOTA + MOTA) / 2 "
                    f"{scored['COMBINED']:.2f}"
                )
        columns = list(table["current"])
        record = ko.choose(table, columns)
        log(
            f"  {'2D+3D' if with_2d else '3D'}: pick {record['pick']}, held-out "
            f"{record['held_out_gain']:+.2f}, {'adopted' if record['adopted'] else 'kept'}"
        )
        records["2d" if with_2d else "3d"] = record | {"table": table}
    return records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, default=data_root() / "KITTI-tracking")
    parser.add_argument("--out", type=Path, default=Path("runs/k3g"))
    parser.add_argument("--detectors", nargs="+", default=list(DETECTORS))
    parser.add_argument("--generic", action="store_true", help="the generic preset's check")
    args = parser.parse_args()
    if args.generic:
        summary = generic_round(args.root, args.out, lambda t: print(t, flush=True))
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "generic.json").write_text(json.dumps(summary, indent=1, default=str))
        return
    names = kb.training_sequences(args.root)
    summary = {}
    for detector in args.detectors:
        runner = kb.Runner(args.root, detector, names, args.out / detector)

        def log(text: str, detector: str = detector) -> None:
            print(f"[{detector}] {text}", flush=True)

        summary[detector] = detector_rounds(runner, detector, log)
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "summary.json").write_text(json.dumps(summary, indent=1, default=str))


if __name__ == "__main__":
    main()
