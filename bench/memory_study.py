"""Appearance-only switches of memory cells against the raw embedding and its moving average.

    python bench/memory_study.py MODEL.pt [MODEL.pt ...] [--market DIR] [--gaps 1 15 30]
    python bench/memory_study.py MODEL.pt [MODEL.pt ...] --baselines

``--baselines``: the detector crops a tracker's appearance update sees (the public detections
covering annotated people, above the tracker's embedding threshold, held-out halves;
``train/context_fit.py``) with every hand-made update as a row (the last embedding, the
moving average swept over momentum, Deep OC-SORT's score-adaptive average, a DeepSORT-style
gallery of the last 100 embeddings compared by its nearest member) beside each model's memory
read alone (a context gate given each crop's context).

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

import numpy as np
import torch

from paths import data_root
from polycepta.appearance.cells import without_memory
from polycepta.appearance.checkpoint import load_polycepta
from polycepta.data.market_tracklets import TrackletConfig, load_market_tracklets
from polycepta.data.quality import ema_estimates, quality_report, raw_estimates
from polycepta.embedding.embedder import make_embedder
from polycepta.tracking.gallery import DEEPSORT_BUDGET
from polycepta.train.dataset import DataConfig, load_training_data
from polycepta.train.memory_fit import memory_report
from polycepta.vectors import l2_normalise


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


def adaptive_estimates(objects, contexts, momentum: float, embed_thresh: float) -> np.ndarray:
    """Deep OC-SORT's average: a = m + (1 - m) (1 - trust), trust from each crop's score."""
    out = []
    for o in objects:
        score = 1.0 - contexts[o.scene, o.track_id][:, 0].astype(np.float64)  # "1 - score"
        trust = np.clip((score - embed_thresh) / (1 - embed_thresh), 0, 1)
        x = l2_normalise(o.embeddings.astype(np.float64))
        smooth = np.empty_like(x)
        smooth[0] = x[0]
        for j in range(1, len(x)):
            a = momentum + (1 - momentum) * (1 - trust[j])
            smooth[j] = l2_normalise(a * smooth[j - 1] + (1 - a) * x[j])
        out.append(smooth)
    return np.concatenate(out).astype(np.float32)


def gallery_report(objects, gaps, budget: int = DEEPSORT_BUDGET) -> dict:
    """Switches, similarity and margin when each object at t is its last ``budget`` crops and
    a later crop is compared with the nearest of them (DeepSORT)."""
    from polycepta.data.quality import _flat_index, _frame_groups

    _, frame, obj = _flat_index(objects)
    unit = l2_normalise(raw_estimates(objects).astype(np.float64))
    row_of = {key: r for r, key in enumerate(zip(obj.tolist(), frame.tolist(), strict=True))}
    start = np.r_[0, np.cumsum([len(o) for o in objects])]
    report = {}
    for gap in gaps:
        sims, margins, switched = [], [], []
        for rows in _frame_groups(objects):
            later = np.array([row_of.get((o, f + gap), -1)
                              for o, f in zip(obj[rows], frame[rows], strict=True)])  # fmt: skip
            rows, later = rows[later >= 0], later[later >= 0]
            if len(rows) == 0:
                continue
            sim = np.stack([  # (k, k): gallery of row i against later crop j, nearest member
                (unit[max(start[obj[r]], r + 1 - budget) : r + 1] @ unit[later].T).max(axis=0)
                for r in rows
            ])  # fmt: skip
            diag = np.diag(sim).copy()
            np.fill_diagonal(sim, -np.inf)
            sims.append(diag)
            margins.append(diag - sim.max(axis=1) if len(rows) > 1 else np.full(len(rows), np.nan))
            np.fill_diagonal(sim, diag)
            switched.append(sim.argmax(axis=0) != np.arange(len(rows)))
        margin = np.concatenate(margins)
        report[f"gap{gap}"] = {
            "similarity": float(np.concatenate(sims).mean()),
            "margin": float(np.nanmean(margin)) if np.isfinite(margin).any() else float("nan"),
            "switches": int(np.concatenate(switched).sum()),
            "pairs": int(sum(len(s) for s in sims)),
        }
    return report


def baseline_rows(objects, contexts, models: dict, gaps) -> list[tuple[str, dict]]:
    """(name, quality report) of every hand-made update and each model's memory alone."""
    from polycepta.tracking.config import TrackerConfig

    thresh = TrackerConfig.high_thresh
    rows = [("last embedding (reid-last)", quality_report(objects, raw_estimates(objects), gaps))]
    for m in (0.8, 0.85, 0.9, 0.93, 0.95, 0.97):
        report = quality_report(objects, ema_estimates(objects, m), gaps)
        rows.append((f"moving average {m}", report))
    for m in (0.9, 0.95):
        estimates = adaptive_estimates(objects, contexts, m, thresh)
        rows.append((f"Deep OC-SORT adaptive {m}", quality_report(objects, estimates, gaps)))
    rows.append(("DeepSORT gallery (100, nearest)", gallery_report(objects, gaps)))
    for name, model in models.items():
        report = memory_report(model, objects, gaps, contexts=contexts, read="memory")
        rows.append((f"{name}: memory alone", report))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+", type=Path)
    parser.add_argument("--data", type=Path, default=data_root())
    parser.add_argument("--market", type=Path, help="a Market-style folder (default: none)")
    parser.add_argument("--gaps", type=int, nargs="+", default=[1, 15, 30])
    parser.add_argument("--cache-dir", type=Path)
    parser.add_argument("--baselines", action="store_true", help="the detector-crop rows")
    args = parser.parse_args()
    torch.set_num_threads(1)  # the cell is dispatch-bound: one thread is faster
    gaps = tuple(args.gaps)
    models = {str(p): load_polycepta(p)[0].eval() for p in args.models}
    embedder = make_embedder("auto", None, threads=2)
    if args.baselines:
        _print_baselines(args, embedder, models, gaps)
        return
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


def _print_baselines(args, embedder, models, gaps) -> None:
    from polycepta.train.context_fit import detection_objects
    from polycepta.train.dataset import sequence_folders

    folders = sequence_folders([args.data])
    objects, contexts = detection_objects(folders, embedder, "val", cache_dir=args.cache_dir)
    print(f"{len(objects)} held-out detector-crop objects, {sum(map(len, objects))} crops")
    print("| update | " + " | ".join(f"k = {k}: switches / similarity / margin" for k in gaps)
          + " |\n|---|" + "---|" * len(gaps))  # fmt: skip
    for name, report in baseline_rows(objects, contexts, models, gaps):
        cells = [report[f"gap{k}"] for k in gaps]
        print(f"| {name} | " + " | ".join(
            f"{c['switches']} / {c['similarity']:.3f} / {c['margin']:.3f}" for c in cells) + " |",
            flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
