"""Appearance quality of a model on sequences it was not trained on (every frame of them).

    python bench/appearance_transfer.py MODEL SEQ... [--weights W] [--cache-dir D]

Prints similarity / margin / appearance-only switches at gaps 1 and 30 for the ImageNet
features (frame t and their moving average), for a backbone trained with the model
(``train --finetune-backbone``; frame t and moving average, in its own space) and for the
model's Polycepta estimates. Train MODEL without SEQ (e.g. leave one sequence out) for a
figure that says what a user's unseen street gets.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from polycepta.appearance.checkpoint import load_polycepta_with_backbone
from polycepta.data.quality import (
    ema_estimates,
    quality_report,
    raw_estimates,
    recurrent_estimates,
)
from polycepta.embedding.backbone import load_backbone, load_trained_blocks
from polycepta.embedding.crops import CropConfig
from polycepta.embedding.embedder import make_embedder
from polycepta.train.dataset import DataConfig, load_training_data
from polycepta.train.finetune import TrainableBackbone, appearance_crops, with_embeddings

GAPS = (1, 30)


def show(name: str, objects, estimates) -> None:
    report = quality_report(objects, estimates, GAPS)
    cells = [
        f"k={g}: {r['similarity']:.4f} / {r['margin']:.4f} / {r['switches']}"
        for g, r in ((g, report[f"gap{g}"]) for g in GAPS)
    ]
    print(f"{name:34s} " + "   ".join(cells), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", type=Path)
    parser.add_argument("sequences", nargs="+", type=Path)
    parser.add_argument(
        "--weights", type=Path, default=os.environ.get("POLYCEPTA_BACKBONE_WEIGHTS")
    )
    parser.add_argument("--cache-dir", type=Path, default=None)
    args = parser.parse_args()

    crop = CropConfig()
    embedder = make_embedder("auto", args.weights, crop, threads=1)
    data = load_training_data(
        args.sequences, embedder, DataConfig(split="none", cache_dir=args.cache_dir), False
    )
    objects = data.train
    cell, meta, state = load_polycepta_with_backbone(args.model)
    print("similarity / margin / switches, every frame of:", ", ".join(map(str, args.sequences)))
    show("ImageNet features, frame t", objects, raw_estimates(objects))
    show("ImageNet features, EMA", objects, ema_estimates(objects))
    if state is not None:
        backbone = load_trained_blocks(load_backbone(args.weights), state, str(args.model))
        trained = TrainableBackbone(backbone, meta["finetuned_blocks"])
        folders = {r["name"]: r["path"] for r in data.sequences}
        crops = appearance_crops(objects, folders, crop, progress=False)
        objects = with_embeddings(objects, trained.embed(trained.inputs(crops)))
        show("trained backbone, frame t", objects, raw_estimates(objects))
        show("trained backbone, EMA", objects, ema_estimates(objects))
    estimates, _ = recurrent_estimates(cell.step, objects, cell.config.state_width)
    show("Polycepta estimates", objects, estimates)


if __name__ == "__main__":
    main()
