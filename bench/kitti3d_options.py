"""Issue #17: the 3D tracker's newer options, measured from the robust settings on training.

    python bench/kitti3d_options.py [--root ../shared/data/KITTI-tracking] [--out runs/k3o]

For each detector the robust protocol's chosen setting (:data:`START`, docs/kitti3d.md) is
the current point. Each round scores every candidate (:func:`candidates`: one change of one
option group) per training sequence (the ten outside val); the best mean rank among the
current point and the candidates is adopted only if the leave-one-sequence-out check agrees
(the rule, choosing on nine sequences, gains on the held-out one on average). An adopted
group leaves the search; the finer grid is rebuilt around the new point. Then, with
``--val``, the final setting (and the starting one, the same-machine baseline) is scored
once on val, 3D only and with the RRC 2D detections (the second setting), with the tracker's
own frame rate (``--val-final-only``: the final setting alone, 3D only). Prints markdown
tables and writes ``OUT/summary.json``.

``--candidates``: "options" (default) the second round's candidates (:func:`candidates`:
coasting, confidence, score-dependent noise, age-dependent max_age, a finer grid), "cascade"
the third round's (:func:`cascade_candidates`: finer and growing distance gates, age order,
rematch of lost tracks, birth velocity, yaw and size noise), "all" both.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import kitti3d as kb
from paths import data_root
from polycepta.io.kitti3d import read_seqmap
from polycepta.tracking3d.config3d import Fusion2DConfig, Tracker3DConfig

SMOOTH = {"measurement_position_std": 0.6, "process_velocity_std": 0.1}
# The robust protocol's settings (docs/kitti3d.md, 2026-12-15): grid point + second stage.
START = {
    "pointrcnn": {**SMOOTH, "dist_gate": 1.5, "low_score": -1.0, "max_age": 20}
    | {"measurement_yaw_std": 0.1},
    "pvrcnn": {**SMOOTH, "high_score": 1.0, "new_track_score": 1.0, "low_score": -1.0}
    | {"measurement_size_std": 0.05, "measurement_yaw_std": 0.1},
    "virconv": {**SMOOTH, "high_score": 1.0, "new_track_score": 1.0, "low_score": -1.0}
    | {"min_hits": 1, "measurement_yaw_std": 0.1},
}
# The settings after the second round (docs/kitti3d.md, 2026-12-18): PV-RCNN adopted low -0.5.
ADOPTED = START | {"pvrcnn": START["pvrcnn"] | {"low_score": -0.5}}
STARTS = {"robust": START, "adopted": ADOPTED}
# Steps of the finer grid around the current point: factors for the Kalman noise, logits for
# the score cuts (the robust grid's levels were 0.6 / 1.0 m, 0.1 / 0.05, 1 / 2 / 3, -2.5 / -1).
NOISE_FACTORS = (0.75, 1.33)
SCORE_STEPS = (-0.5, 0.5)
# Confidence cuts are set relative to high_score (the detectors' score scales differ).
COAST_CONFIDENCE_STEPS = (1.0, 3.0)
OUTPUT_CONFIDENCE_STEPS = (-1.0, 0.0)
ROUNDS = 2
# The 2026-12-18 (third) round's candidates (:func:`cascade_candidates`): distance-gate steps
# (metres) and its growth per missed frame (metres) and per unit of speed (metres per m/frame),
# the rematch round's gate beyond the current one and the birth-velocity gate (metres), and
# factors for the yaw and size Kalman noise (never searched before except one yaw / size
# measurement step in the robust protocol's second stage).
GATE_STEPS = (-0.25, 0.25)
GATE_PER_MISS = (0.1, 0.25)
GATE_PER_SPEED = (0.5, 1.0)
REMATCH_BEYOND = (1.0, 2.0)
BIRTH_GATES = (2.0, 4.0)
SHAPE_NOISE_FACTORS = (0.5, 2.0)
SHAPE_NOISE = ("process_yaw_std", "measurement_yaw_std", "process_size_std")
SHAPE_NOISE += ("measurement_size_std",)
TENTATIVE_STEPS = (1, 2)  # frames a tentative track may miss, added to the current limit


def candidates(c: Tracker3DConfig) -> dict[str, dict[str, dict]]:
    """Option group -> label -> config changes, each one step from the current config ``c``."""
    h = c.high_score
    coast = {f"coast {n}": {"coast_output_frames": n} for n in (1, 2)}
    for n in (1, 2):
        for step in COAST_CONFIDENCE_STEPS:
            change = {"coast_output_frames": n, "coast_min_confidence": h + step}
            coast[f"coast {n}, conf >= high{step:+g}"] = change
    grid: dict[str, dict[str, dict]] = {"mpos": {}, "pvel": {}, "high": {}, "low": {}}
    for f in NOISE_FACTORS:
        mpos, pvel = c.measurement_position_std * f, c.process_velocity_std * f
        grid["mpos"][f"mpos {mpos:.3g}"] = {"measurement_position_std": mpos}
        grid["pvel"][f"pvel {pvel:.3g}"] = {"process_velocity_std": pvel}
    for step in SCORE_STEPS:
        if c.low_score < h + step:
            grid["high"][f"high {h + step:g}"] = {
                "high_score": h + step,
                "new_track_score": h + step,
            }
        if c.low_score + step < h:
            grid["low"][f"low {c.low_score + step:g}"] = {"low_score": c.low_score + step}
    return {
        "coast": coast,
        "noise": {f"noise/logit {s:g}": {"measurement_std_per_logit": s} for s in (0.25, 0.5, 1.0)},
        "age": {
            "age +0.5/hit": {"max_age_per_hit": 0.5, "max_age_cap": 2 * c.max_age},
            "max_age 5 +0.5/hit": {"max_age": 5, "max_age_per_hit": 0.5, "max_age_cap": c.max_age},
        },
        "confidence": {
            f"out conf >= high{s:+g}": {"output_min_confidence": h + s}
            for s in OUTPUT_CONFIDENCE_STEPS
        },
        **grid,
    }


def cascade_candidates(c: Tracker3DConfig) -> dict[str, dict[str, dict]]:
    """The third round's option groups (issue #17, 2026-12-18), one step from ``c``: a finer
    distance gate and gates that grow with missed frames or speed, stage 1 in order of track
    age, a looser rematch round for lost tracks, a velocity prior at birth, yaw / size noise."""
    groups: dict[str, dict[str, dict]] = {"gate": {}, "gate growth": {}}
    if c.cost == "dist":
        for step in GATE_STEPS:
            groups["gate"][f"gate {c.dist_gate + step:g}"] = {"dist_gate": c.dist_gate + step}
        for g in GATE_PER_MISS:
            groups["gate growth"][f"gate +{g:g}/miss"] = {"dist_gate_per_miss": g}
        for g in GATE_PER_SPEED:
            groups["gate growth"][f"gate +{g:g}*speed"] = {"dist_gate_per_speed": g}
    groups["age order"] = {"match by age": {"match_by_age": True}}
    # metres beyond the current gate (dist_gate is the metre scale for the other costs too)
    groups["rematch"] = {
        f"rematch {c.dist_gate + b:g} m": {"rematch_dist_gate": c.dist_gate + b}
        for b in REMATCH_BEYOND
    }
    groups["birth"] = {f"birth v {g:g} m": {"birth_velocity_gate": g} for g in BIRTH_GATES}
    for name in SHAPE_NOISE:
        short = name.replace("_std", "").replace("measurement", "meas").replace("process", "proc")
        groups[short] = {
            f"{short} x{f:g}": {name: getattr(c, name) * f} for f in SHAPE_NOISE_FACTORS
        }
    return {group: options for group, options in groups.items() if options}


def life_candidates(c: Tracker3DConfig) -> dict[str, dict[str, dict]]:
    """Two output / life-cycle choices never searched before: reporting the matched
    detection's box instead of the Kalman one, and tentative tracks that survive misses."""
    return {
        "output box": {"output detection box": {"output_box": "detection"}},
        "tentative": {
            f"tentative age {a}": {"tentative_max_age": c.tentative_max_age + a}
            for a in TENTATIVE_STEPS
        },
    }


# Candidate sets of the search (``--candidates``): the second round's (2026-12-18 morning) and
# the third's ("cascade+" adds two life-cycle groups to it), or all.
CANDIDATE_SETS = {
    "options": candidates,
    "cascade": cascade_candidates,
    "cascade+": lambda c: cascade_candidates(c) | life_candidates(c),
    "all": lambda c: candidates(c) | cascade_candidates(c) | life_candidates(c),
}


def _key(config: Tracker3DConfig) -> str:
    """One key per tracker setting, however its changes were spelt."""
    return json.dumps(kb.changed_fields(config), sort_keys=True, default=str)


def cache_key(changes: dict) -> str:
    return _key(dataclasses.replace(Tracker3DConfig(), **changes))


def cache_from_summary(entry: dict, make) -> dict[str, dict]:
    """Setting key -> per-sequence HOTA from one detector's entry of an earlier summary.json,
    replaying its rounds with ``make`` (a superset of the candidate set it was run with):
    the scores are deterministic, so an extended search need not score them again."""
    current, cache = dict(entry["start"]), {}
    for record in entry["rounds"]:
        config = dataclasses.replace(Tracker3DConfig(), **current)
        options = {label: ch for group in make(config).values() for label, ch in group.items()}
        for label, scores in record["table"].items():
            cache[cache_key(current | options.get(label, {}))] = scores
        if record["adopted"]:
            current |= options[record["pick"]]
    return cache


def search(
    runner: kb.Runner,
    start: dict,
    log,
    rounds: int = ROUNDS,
    make=candidates,
    cache: dict | None = None,
) -> tuple[dict, list]:
    """Rounds of ``make`` (a :data:`CANDIDATE_SETS` entry) from ``start`` -> (final changes,
    per-round records). ``cache``: setting key -> scores already known (see
    :func:`cache_from_summary`), filled with the new ones."""
    cache = {} if cache is None else cache

    def score(config: Tracker3DConfig) -> dict:
        key = _key(config)
        if key not in cache:
            cache[key] = kb._per_sequence_hota(runner, config)
        return cache[key]

    current, done, records = dict(start), set(), []
    base = score(dataclasses.replace(Tracker3DConfig(), **current))
    log(f"    current: HOTA {base['COMBINED']:.2f}")
    for round_ in range(1, rounds + 1):
        config = dataclasses.replace(Tracker3DConfig(), **current)
        table, group_of = {"current": base}, {}
        for group, options in make(config).items():
            if group in done:
                continue
            for label, change in options.items():
                table[label] = score(dataclasses.replace(config, **change))
                group_of[label] = group
                log(f"    round {round_}: {label}: HOTA {table[label]['COMBINED']:.2f}")
        record = choose(table, runner.names)
        records.append({"round": round_, **record, "table": table})
        log(
            f"    round {round_}: best rank {record['pick']} ({record['rank']:.2f} vs current "
            f"{record['current_rank']:.2f}), held-out gain {record['held_out_gain']:+.2f} -> "
            f"{'adopted' if record['adopted'] else 'kept current'}"
        )
        if not record["adopted"]:
            break
        current |= make(config)[group_of[record["pick"]]][record["pick"]]
        done.add(group_of[record["pick"]])
        base = table[record["pick"]]
    return current, records


def choose(table: dict[str, dict[str, float]], seqs: list[str]) -> dict:
    """The robust rule: best mean rank among current and candidates, adopted only when the
    leave-one-sequence-out check (choose on nine, score the tenth) gains on average."""
    ranks = kb.mean_rank(table, seqs)
    pick = kb.RULES["best mean rank"](table, seqs)
    loo = kb.leave_one_out(table, seqs, "current")["best mean rank"]
    gain = loo["mean_gain"]
    return {
        "pick": pick,
        "rank": ranks[pick],
        "current_rank": ranks["current"],
        "held_out_gain": gain,
        "held_out_picks": loo["picks"],
        "adopted": pick != "current" and gain > 0,
    }


def report_val(
    root: Path, detector: str, val: list[str], out: Path, settings: dict, with_2d: bool = True
) -> dict:
    """Label -> (val scores, tracker frames/s) for each setting, 3D only and (``with_2d``)
    2D+3D."""
    runner = kb.Runner(root, detector, val, out)
    rows = {}
    for label, changes in settings.items():
        config = dataclasses.replace(Tracker3DConfig(), **changes)
        rows[f"{label} (3D only)"] = runner.score(config, full=True)
        if not with_2d:
            continue
        fused = dataclasses.replace(config, fusion2d=Fusion2DConfig())
        rows[f"{label} 2D+3D"] = runner.score(fused, with_2d=True, full=True)
    return rows


def training_table(summary: dict, round_: int = 1) -> list[str]:
    """Markdown rows of round ``round_`` for every detector in ``summary`` that had one:
    candidate -> combined training HOTA (mean rank among the round's points)."""
    detectors = [d for d in START if len(summary.get(d, {}).get("rounds", ())) >= round_]
    firsts = {d: summary[d]["rounds"][round_ - 1] for d in detectors}
    labels = list(dict.fromkeys(label for r in firsts.values() for label in r["table"]))
    lines = ["| candidate | " + " | ".join(detectors) + " |", "|---" * (len(detectors) + 1) + "|"]
    ranks = {d: kb.mean_rank(r["table"], summary["train"]) for d, r in firsts.items()}
    for label in labels:
        cells = []
        for d in detectors:
            entry = firsts[d]["table"].get(label)
            cells.append(
                "" if entry is None else f"{entry['COMBINED']:.2f} ({ranks[d][label]:.1f})"
            )
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--root", type=Path, default=data_root() / "KITTI-tracking")
    parser.add_argument("--out", type=Path, default=Path("runs/kitti3d-options"))
    parser.add_argument("--detectors", nargs="+", default=list(START), choices=list(START))
    parser.add_argument("--rounds", type=int, default=ROUNDS)
    parser.add_argument("--val", action="store_true", help="score the final settings on val")
    parser.add_argument(
        "--val-final-only",
        action="store_true",
        help="with --val: score only the final setting, 3D only, and only if it is not the "
        "start (no baseline re-score, no 2D+3D row: the fewest looks at val)",
    )
    parser.add_argument("--candidates", default="options", choices=list(CANDIDATE_SETS))
    parser.add_argument(
        "--reuse",
        type=Path,
        nargs="*",
        default=[],
        help="summary.json files of earlier searches whose scores are reused (not rescored)",
    )
    parser.add_argument(
        "--start",
        default="robust",
        choices=list(STARTS),
        help="current point of round 1: the robust settings or those adopted by round two",
    )
    parser.add_argument(
        "--table", type=Path, help="only print a round's training table of this summary.json"
    )
    parser.add_argument("--table-round", type=int, default=1, help="the round --table prints")
    args = parser.parse_args()
    if args.table is not None:
        summary = json.loads(args.table.read_text())
        print("\n".join(training_table(summary, args.table_round)))
        return
    gt = args.root / "gt"
    val = list(read_seqmap(gt / "evaluate_tracking.seqmap.val"))
    train = [n for n in read_seqmap(gt / "evaluate_tracking.seqmap.training") if n not in val]
    summary: dict = {"date": time.strftime("%Y-%m-%d"), "train": train, "val": val}
    summary["candidates"] = args.candidates
    table = ["| detector / setting | " + " | ".join(kb.REPORTED) + " | tracker frames/s |"]
    table.append("|" + "---|" * (len(kb.REPORTED) + 2))
    log = lambda line: print(line, flush=True)  # noqa: E731
    starts = STARTS[args.start]
    summary["start"] = args.start
    for detector in args.detectors:
        log(f"{detector}: searching on training")
        runner = kb.Runner(args.root, detector, train, args.out / detector / "train")
        make = CANDIDATE_SETS[args.candidates]
        cache: dict = {}
        for path in args.reuse:
            earlier = json.loads(path.read_text())
            if detector in earlier:
                cache |= cache_from_summary(earlier[detector], CANDIDATE_SETS["all"])
        final, records = search(runner, starts[detector], log, args.rounds, make, cache)
        fused = dataclasses.replace(Tracker3DConfig(), **final, fusion2d=Fusion2DConfig())
        train_2d = runner.score(fused, with_2d=True)[0]["HOTA"]
        log(f"    final: {final}\n    final 2D+3D training HOTA {train_2d:.2f}")
        entry = {"start": starts[detector], "final": final, "rounds": records}
        entry["train_2d3d"] = train_2d
        if args.val:
            settings = {} if args.val_final_only else {"start": starts[detector]}
            if final != starts[detector]:
                settings["final"] = final
            out = args.out / detector / "val"
            rows = report_val(args.root, detector, val, out, settings, not args.val_final_only)
            for name, (scores, fps) in rows.items():
                table.append(kb.row(f"{detector}: {name}", scores, fps))
            entry["val"] = {name: {**s, "fps": fps} for name, (s, fps) in rows.items()}
            log("\n".join(table))
        summary[detector] = entry
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "summary.json").write_text(json.dumps(summary, indent=1, default=str))


if __name__ == "__main__":
    main()
