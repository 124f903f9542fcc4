"""The association rules side by side: training halves, held-out halves, full sequences and a
leave-one-sequence-out choice, as Markdown tables, from the JSON lines of tune_tracker.

    for s in train val full; do
        python bench/tune_tracker.py --grid GRID.json --split $s --json OUT_$s.jsonl
    done
    python bench/association_table.py OUT_train.jsonl OUT_val.jsonl OUT_full.jsonl

Every grid point is one row. Leave one out: for each of the four full sequences, the point
with the best mean HOTA over the other three is chosen and scored on the one left out,
beside the defaults and motion only. Nothing here is chosen on the sequence it scores.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

FULL = ("MOT16-09", "PETS09-S2L1", "TUD-Campus", "TUD-Stadtmitte")
DEFAULTS = {"cue": "reid"}
MOTION_ONLY = {"cue": "none"}


def label(point: dict) -> str:
    """A row name: the point's fields other than the cue, or 'defaults'."""
    rest = {k: v for k, v in point.items() if k != "cue"}
    text = ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in rest.items())
    cue = point.get("cue", "none")
    return f"{cue}: {text}" if text else f"{cue} (defaults)"


def read(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def rule_table(train, val, full) -> list[str]:
    head = "| rule | train HOTA / IDF1 / IDSW | held-out HOTA / IDF1 / IDSW | "
    head += " | ".join(f"{s} (full) HOTA / IDF1" for s in FULL) + " |"
    lines = [head, "|---" * (3 + len(FULL)) + "|"]
    for a, b, c in zip(train, val, full, strict=True):
        if not a["point"] == b["point"] == c["point"]:
            raise SystemExit("the three files were not made from the same grid")
        cells = [
            label(a["point"]),
            f"{a['HOTA']:.1f} / {a['IDF1']:.1f} / {a['IDSW']}",
            f"{b['HOTA']:.1f} / {b['IDF1']:.1f} / {b['IDSW']}",
        ]
        for s in FULL:
            v = c["per_sequence"][s]
            cells.append(f"{v['HOTA']:.1f} / {v['IDF1']:.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def leave_one_out(full) -> list[str]:
    def find(point):
        return next(r for r in full if r["point"] == point)

    lines = [
        "| left out | chosen on the other three | its HOTA / IDF1 | defaults | motion only |",
        "|---|---|---|---|---|",
    ]
    for out in FULL:
        others = [s for s in FULL if s != out]
        best = max(full, key=lambda r: sum(r["per_sequence"][s]["HOTA"] for s in others))
        cells = [out, label(best["point"])]
        for row in (best, find(DEFAULTS), find(MOTION_ONLY)):
            v = row["per_sequence"][out]
            cells.append(f"{v['HOTA']:.1f} / {v['IDF1']:.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("train", type=Path)
    parser.add_argument("val", type=Path)
    parser.add_argument("full", type=Path)
    args = parser.parse_args()
    train, val, full = read(args.train), read(args.val), read(args.full)
    best = max(train, key=lambda r: r["HOTA"])
    print("\n".join(rule_table(train, val, full)))
    print(f"\nBest on the training halves: {label(best['point'])} ({best['HOTA']:.1f} HOTA)\n")
    print("\n".join(leave_one_out(full)))


if __name__ == "__main__":
    main()
