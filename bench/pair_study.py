"""What the cues are worth on the pairs the tracker weighs (pairs of ``bench/pair_scorer.py``).

    python bench/pair_study.py PAIRS.npz [PAIRS2.npz ...]

Per sequence, over the *near* pairs (a track's rows with more than one open candidate that
overlaps it, the choices stage 1 actually has to make): how well similarity and IoU each
separate the true pair from its rivals (ROC AUC, 0.5 = chance), their means for true pairs
and rivals, and in how many such rows with exactly one true candidate each score ranks it
first: IoU alone, similarity alone, the paper's fusion at the sequence's frame rate (default
weights; ``1 - IoU * score`` against ``1 - cos``), and the learned scorer fitted without
that sequence (leave one sequence out).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pair_scorer import fit_on, load_pairs
from polycepta.tracking.config import FusionConfig
from polycepta.tracking.pair_scorer import FEATURES

COLUMN = {name: i for i, name in enumerate(FEATURES)}


def auc(positive: np.ndarray, negative: np.ndarray) -> float:
    """P(a random positive scores above a random negative), ties counted half."""
    if len(positive) == 0 or len(negative) == 0:
        return float("nan")
    values = np.concatenate([positive, negative])
    order = values.argsort(kind="stable")
    ranks = np.empty(len(values))
    ranks[order] = np.arange(1, len(values) + 1)
    for v in np.unique(values):  # average ranks of ties
        tied = values == v
        ranks[tied] = ranks[tied].mean()
    wins = ranks[: len(positive)].sum() - len(positive) * (len(positive) + 1) / 2
    return float(wins / (len(positive) * len(negative)))


def top1(score: np.ndarray, labels: np.ndarray, rows: np.ndarray) -> tuple[int, int]:
    """Rows with exactly one true candidate among several where ``score`` ranks it first."""
    right = total = 0
    for row in np.unique(rows):
        at = rows == row
        if at.sum() < 2 or labels[at].sum() != 1:
            continue
        total += 1
        right += int(labels[at][np.argmax(score[at])])
    return right, total


def study(pairs: dict) -> list[str]:
    lines = []
    for name, (x, y, groups, fps) in pairs.items():
        iou, sim = x[:, COLUMN["iou"]], x[:, COLUMN["similarity"]]
        rows = groups[:, 0] * 1_000_000 + groups[:, 1]
        _, inverse, counts = np.unique(rows, return_inverse=True, return_counts=True)
        near = (counts[inverse] > 1) & (iou > 0)
        alpha = FusionConfig().at_frame_rate(float(fps[0])).alpha
        paper = -(alpha * (1 - iou * x[:, COLUMN["score"]]) + (1 - alpha) * (1 - sim))
        learned = fit_on(pairs, {name}, "study").logit(x)
        ranked = " ".join(
            "{}/{}".format(*top1(s[near], y[near], rows[near])) for s in (iou, sim, paper, learned)
        )
        lines.append(
            f"| {name} | {int(near.sum())} | {auc(sim[near & y], sim[near & ~y]):.3f} | "
            f"{auc(iou[near & y], iou[near & ~y]):.3f} | {sim[near & y].mean():.2f} / "
            f"{sim[near & ~y].mean():.2f} | {iou[near & y].mean():.2f} / "
            f"{iou[near & ~y].mean():.2f} | " + " | ".join(ranked.split()) + " |"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pairs", type=Path, nargs="+")
    args = parser.parse_args()
    for path in args.pairs:
        print(f"\n{path}\n")
        print(
            "| sequence | near pairs | AUC cosine | AUC IoU | cosine true / rival | "
            "IoU true / rival | top-1 IoU | top-1 cosine | top-1 paper | top-1 learned (LOSO) |"
        )
        print("|---" * 10 + "|")
        print("\n".join(study(load_pairs(path))))


if __name__ == "__main__":
    main()
