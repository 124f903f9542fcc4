"""What a memory gate did in a real run: its value against the crop's coverage and score.

    python bench/gate_plot.py MODEL.pt [MODEL.pt ...] --sequence MOT16-09 --out PNG

Tracks the training half of ``--sequence`` with ``--cue polycepta`` and each model (today's
tracker defaults), collects ``--diagnostics``' rows (the memory gate g of every update and the
observation's context that set it: :class:`~polycepta.tracking.sequence.MatchDiagnostics`)
and draws g against the coverage by other detections and against the detection score, one
colour per model; prints the gate's median by coverage band.
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
import warnings
from pathlib import Path

import numpy as np

from paths import data_root
from polycepta.embedding.cache import build_cache
from polycepta.io.mot import load_sequence
from polycepta.tracking.build import (
    AppearanceOptions,
    PrecomputedEmbedder,
    build_embedder,
    build_tracker,
)
from polycepta.tracking.config import TrackerConfig
from polycepta.tracking.sequence import DIAGNOSTIC_COLUMNS, MatchDiagnostics, track_sequence
from tune_tracker import halves

COVER_BANDS = (0.0, 0.01, 0.2, 0.4, 1.01)  # coverage bands of the printed medians
COLOURS = ("#3a6fb0", "#d4553a", "#4a9a4a", "#888")  # then again from the first


def gate_rows(model: Path, folder: Path, cache_dir: Path | None) -> dict[str, np.ndarray]:
    """The diagnostics columns of the updates a polycepta run with ``model`` made."""
    options = AppearanceOptions(cue="polycepta", model=model)
    seq = load_sequence(folder, with_gt=False)
    embedder = build_embedder(options)
    cached = build_cache(seq, embedder, cache_dir, include_det=True, progress=False)
    pre = PrecomputedEmbedder(cached.det, embedder.crop, embedder.fingerprint)
    with warnings.catch_warnings():  # a gate of fixed rate says so; that is for users
        warnings.simplefilter("ignore")
        tracker = build_tracker(TrackerConfig(), options, seq.info.frame_rate, embedder=pre)
    diagnostics = MatchDiagnostics()
    track_sequence(seq, tracker, progress=False, diagnostics=diagnostics)
    table = diagnostics.table()
    table = table[np.isfinite(table[:, DIAGNOSTIC_COLUMNS.index("memory_gate")])]
    return {name: table[:, i] for i, name in enumerate(DIAGNOSTIC_COLUMNS)}


def plot(runs: dict[str, dict[str, np.ndarray]], title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), sharey=True)
    for (label, rows), colour in zip(runs.items(), itertools.cycle(COLOURS), strict=False):
        for ax, column in zip(axes, ("context_coverage", "context_score"), strict=True):
            ax.scatter(rows[column], rows["memory_gate"], s=4, alpha=0.35, color=colour,
                       label=label, rasterized=True)  # fmt: skip
    axes[0].set_xlabel("coverage by another detection")
    axes[1].set_xlabel("detection score")
    axes[0].set_ylabel("memory gate g (share of the crop taken in)")
    axes[0].set_yscale("log")
    axes[1].legend(fontsize=7, markerscale=3, loc="lower right")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)  # a small PNG for the docs
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+", type=Path)
    parser.add_argument("--labels", nargs="+", help="one per model (default: file names)")
    parser.add_argument("--data", type=Path, default=data_root())
    parser.add_argument("--sequence", default="MOT16-09")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--cache-dir", type=Path)
    args = parser.parse_args()
    cut = Path(tempfile.gettempdir()) / "halves"  # where tune_tracker cuts them too
    folder = next(f for f in halves(args.data, cut, "train") if f.name == args.sequence)
    labels = args.labels or [m.stem for m in args.models]
    runs = {}
    for label, model in zip(labels, args.models, strict=True):
        runs[label] = rows = gate_rows(model, folder, args.cache_dir)
        band = np.digitize(rows["context_coverage"], COVER_BANDS) - 1
        medians = [
            f"{COVER_BANDS[b]:.2f}-{min(COVER_BANDS[b + 1], 1):.2f}: "
            f"{np.median(rows['memory_gate'][band == b]):.4f} ({int((band == b).sum())})"
            for b in range(len(COVER_BANDS) - 1)
            if (band == b).any()
        ]
        print(f"{label}: {len(rows['memory_gate'])} updates; median g by coverage", *medians)
    plot(runs, f"{args.sequence}, training half: the memory gate of every update", args.out)
    print(f"-> {args.out}")


if __name__ == "__main__":
    main()
