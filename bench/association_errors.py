"""Where stage 1 goes wrong: every stage-1 decision of a track, sorted against the ground truth.

    python bench/association_errors.py [--split train|val|full] [--point JSON ...]

For each tracker setting (``--point``: a tune_tracker grid point, repeatable; default the
defaults), the training halves (or ``--split``) are tracked with ``Tracker.pair_log`` on, and
each stage-1 row whose track's last measured box covers a known person (IoU >= 0.5, one to
one per frame, as ``bench/pair_scorer.py`` labels pairs) is put in one category:

- ``right``: matched to its person's detection;
- ``to_other``: matched to another person's detection while its own was open;
- ``to_nobody``: matched to a detection on no one while its own was open;
- ``lost_to_twin``: left unmatched while its person's detection went to another track on the
  same person (two tracks on one person);
- ``lost_to_other``: left unmatched while its person's detection went to another person's track;
- ``refused_gate``: its person's detection was forbidden (motion gate);
- ``refused_cost``: its person's detection was open but cost more than the stage's limit;
- ``took_other``: its person had no detection and it took another person's.

A table per sequence (counts), then the combined counts.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections import Counter
from pathlib import Path

import numpy as np

from pair_scorer import IGNORED, identify, person_lookup
from paths import data_root
from polycepta.io.mot import ScoreRule, apply_score_rule, auto_score_rule, load_sequence
from polycepta.tracking.assignment import linear_assignment
from polycepta.tracking.build import build_tracker
from polycepta.tracking.cost import FORBIDDEN
from polycepta.tracking.fusion import fused_cost
from polycepta.tracking.sequence import track_sequence
from tune_tracker import PointScorer, config_of, halves

CATEGORIES = (
    "right",
    "to_other",
    "to_nobody",
    "lost_to_twin",
    "lost_to_other",
    "refused_gate",
    "refused_cost",
    "took_other",
)


def categorise(who, what, cost, matches, limit) -> Counter:
    """Counts of :data:`CATEGORIES` for one stage-1 match.

    who: (m,) person of each track (< 0: unknown, skipped); what: (n,) person of each
    detection (-1 nobody, -2 distractor); cost (m, n); matches (k, 2) rows and columns.
    """
    got = dict(zip(matches[:, 0].tolist(), matches[:, 1].tolist(), strict=True))
    holder = {col: row for row, col in got.items()}
    counts = Counter()
    for row in np.flatnonzero(who >= 0):
        own = np.flatnonzero(what == who[row])
        col = got.get(int(row))
        if len(own) == 0:
            if col is not None and what[col] >= 0:
                counts["took_other"] += 1
            continue
        own = int(own[0])
        if cost[row, own] == FORBIDDEN:
            counts["refused_gate"] += 1
        elif cost[row, own] > limit and col is None:
            counts["refused_cost"] += 1
        elif col == own:
            counts["right"] += 1
        elif col is not None:
            counts["to_nobody" if what[col] < 0 else "to_other"] += int(what[col] != IGNORED)
        elif own in holder:
            counts["lost_to_twin" if who[holder[own]] == who[row] else "lost_to_other"] += 1
    return counts


class DecisionLog:
    """A ``Tracker.pair_log`` that sorts each stage-1 decision (:func:`categorise`)."""

    def __init__(self, tracker, gt):
        self.tracker, self.frames, self.counts = tracker, person_lookup(gt), Counter()

    def __call__(self, frame, track_ids, observed, observed_frame, det_boxes, evidence):
        if len(track_ids) == 0 or len(det_boxes) == 0:
            return
        who = np.array(
            [
                identify(self.frames, int(f), box[None])[0]
                for f, box in zip(observed_frame, observed, strict=True)
            ]
        )
        what = identify(self.frames, int(frame), det_boxes)
        tracker = self.tracker
        cost = fused_cost(evidence, tracker.fusion, tracker.pair_scorer)
        matches, _, _ = linear_assignment(cost, tracker.config.match_thresh_high)
        self.counts += categorise(who, what, cost, matches, tracker.config.match_thresh_high)


def decisions(folders, scorer: PointScorer, point: dict) -> dict[str, Counter]:
    config, options = config_of(point)
    pres = scorer.embedders_for(options) if options.cue != "none" else [None] * len(folders)
    out = {}
    for folder, pre in zip(folders, pres, strict=True):
        raw = load_sequence(folder, with_gt=True, score_rule=None)
        rule = point.get("score_rule", "auto")
        rule = auto_score_rule(raw.det.score) if rule == "auto" else ScoreRule(**rule)
        seq = dataclasses.replace(raw, det=apply_score_rule(raw.det, rule))
        tracker = build_tracker(config, options, seq.info.frame_rate, embedder=pre)
        tracker.pair_log = log = DecisionLog(tracker, seq.gt)
        track_sequence(seq, tracker, progress=False)
        out[seq.info.name] = log.counts
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", choices=("train", "val", "full"), default="train")
    parser.add_argument("--point", type=json.loads, action="append")
    parser.add_argument("--data", type=Path, default=data_root())
    parser.add_argument("--halves-dir", type=Path, default=Path("/tmp/halves"))
    parser.add_argument("--cache-dir", type=Path, default=None)
    args = parser.parse_args()
    folders = halves(args.data, args.halves_dir, args.split)
    scorer = PointScorer(
        [(f, load_sequence(f, with_gt=False, score_rule=None)) for f in folders],
        None,
        args.cache_dir,
        args.halves_dir / "camera_motion" / args.split,
    )
    header = "| sequence | " + " | ".join(CATEGORIES) + " |"
    for point in args.point or [{"cue": "reid-ema"}]:
        per = decisions(folders, scorer, point)
        print(f"\n{json.dumps(point)} ({args.split})\n\n{header}")
        print("|---" * (len(CATEGORIES) + 1) + "|")
        for name, counts in [*per.items(), ("combined", sum(per.values(), Counter()))]:
            print(f"| {name} | " + " | ".join(str(counts[c]) for c in CATEGORIES) + " |")


if __name__ == "__main__":
    main()
