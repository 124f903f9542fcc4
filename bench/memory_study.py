"""Appearance-only switches of memory cells against the raw embedding and its moving average.

    python bench/memory_study.py MODEL.pt [MODEL.pt ...] [--market DIR] [--gaps 1 15 30]

Objects: the held-out second halves of the shared sequences, from the annotated boxes (gt)
and from the public detections covering them (det), and, with --market, the tracklets of the
100 Market-1501 identities held out from the shipped ReID backbone's training (their
embeddings are as clean as an unseen person's). Rows: raw embedding, EMA 0.9, the first model's
paper cell (memory off), each model's memory readout. Cells: switches / pairs at each gap
("-" where the objects have no pair at that gap: Market tracklets step by 15 and 30).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from paths import data_root
from polycepta.appearance.cells import without_memory
from polycepta.appearance.checkpoint import load_polycepta
from polycepta.data.market_tracklets import TrackletConfig, load_market_tracklets
from polycepta.data.quality import ema_estimates, quality_report, raw_estimates
from polycepta.embedding.embedder import make_embedder
from polycepta.train.dataset import DataConfig, load_training_data
from polycepta.train.memory_fit import memory_report


def _cell(report: dict, gap: int) -> str:
    row = report[f"gap{gap}"]
    return f"{row['switches']} / {row['pairs']}" if row["pairs"] else "-"


def rows_for(objects, models: dict, gaps: tuple[int, ...]) -> list[tuple[str, dict]]:
    """(name, quality report) of every estimate on ``objects``."""
    first = next(iter(models.values()))
    rows = [
        ("raw embedding", quality_report(objects, raw_estimates(objects), gaps)),
        ("EMA 0.9", quality_report(objects, ema_estimates(objects), gaps)),
        ("paper cell (memory off)", memory_report(without_memory(first), objects, gaps)),
    ]
    return rows + [(name, memory_report(m, objects, gaps)) for name, m in models.items()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+", type=Path)
    parser.add_argument("--data", type=Path, default=data_root())
    parser.add_argument("--market", type=Path, help="a Market-style folder (default: none)")
    parser.add_argument("--gaps", type=int, nargs="+", default=[1, 15, 30])
    parser.add_argument("--cache-dir", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(1)  # the cell is dispatch-bound: one thread is faster
    gaps = tuple(args.gaps)
    models = {str(p): load_polycepta(p)[0].eval() for p in args.models}
    embedder = make_embedder("auto", None, threads=2)
    sets = {}
    for boxes in ("gt", "det"):
        config = DataConfig(boxes=boxes, cache_dir=args.cache_dir)
        sets[f"{boxes} held-out halves"] = load_training_data(
            [args.data], embedder, config, progress=False
        ).validation
    if args.market:
        held_out = TrackletConfig(identities="held-out")
        sets["Market-1501 held-out identities"] = load_market_tracklets(
            args.market, embedder, held_out, args.cache_dir, progress=False
        )
    header = "| objects | estimate | " + " | ".join(f"k = {k}" for k in gaps) + " |"
    print(header + "\n|---|---|" + "---|" * len(gaps))
    for label, objects in sets.items():
        for name, report in rows_for(objects, models, gaps):
            cells = " | ".join(_cell(report, k) for k in gaps)
            print(f"| {label} ({len(objects)}) | {name} | {cells} |", flush=True)


if __name__ == "__main__":
    main()
