"""Train the default model shipped in ``src/polycepta/models/`` and write its model card.

    python bench/make_default_model.py [--data ../shared/data] [--weights FILE] [--epochs 5]

The recipe is the package's ``shipped`` preset (``polycepta.train.presets``, also
``polycepta train --preset shipped``); every TrainConfig field is an option over it.

Half-val protocol: every sequence's first half of frames trains, its second half validates;
the best epoch on validation (fewest appearance-only switches at gaps 1 and 30) is kept. The
appearance memory (ours) is then fitted over that cell on the training halves alone
(``train/memory_fit.py``, a fixed number of steps). ``--cell FILE`` starts from a trained
cell instead of training one.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import time
from pathlib import Path

import torch

from paths import data_root
from polycepta.appearance.checkpoint import DEFAULT_MODEL, read_checkpoint
from polycepta.appearance.model import Polycepta, PolyceptaConfig
from polycepta.commands.common import add_market_args, market_config_from
from polycepta.commands.options import add_config_args, config_from_args
from polycepta.data.quality import ema_estimates, quality_report, raw_estimates
from polycepta.embedding.embedder import make_embedder
from polycepta.train.dataset import DataConfig, add_market_tracklets, load_training_data
from polycepta.train.loop import TrainConfig, train_polycepta
from polycepta.train.memory_fit import add_memory_to_checkpoint
from polycepta.train.presets import PRESETS

RECIPE = PRESETS["shipped"]

GAPS = (1, 15, 30)

REPO = Path(__file__).resolve().parents[1]


def _row(name: str, v: dict) -> str:
    return (
        f"| {name} | {v['similarity']:.4f} | {v['margin']:.4f} | {v['switches']} / {v['pairs']} |"
    )


def _gate_words(path: Path) -> str:
    """The fitted memory gate at agreement 0 and 1, in words (empty for a gate that reads the
    state or the context too)."""
    from polycepta.appearance.checkpoint import load_polycepta

    model, _ = load_polycepta(path)
    if model.gate_from_state or model.gate_from_context:  # more inputs than the agreement
        return ""
    with torch.no_grad():
        low, high = torch.sigmoid(model.memory_gate(torch.tensor([[0.0], [1.0]]))).flatten()
    return (
        f" The fitted gate lets a crop in with weight {low:.3f} at agreement 0 and {high:.3f} "
        "at agreement 1: reading the memory alone, a track keeps close to a moving average at "
        f'momentum {1 - (low + high) / 2:.2f} (docs/results.md, "What the memory is in '
        'tracking").'
    )


def model_card(path: Path, seconds: float) -> str:
    meta = read_checkpoint(path)["metadata"]
    lines = [
        "# Model card: polycepta_mot_halfval.pt",
        "",
        "The Polycepta cell (paper defaults: d_f 576, d_s 24, d_l 6, VRR and U-gate on) with our "
        "appearance memory, trained "
        "with `bench/make_default_model.py` on the ground-truth pedestrian tracks of the shared "
        "MOTChallenge sequences (MOT16-09, the 30-frame MOT16 cuts, PETS09-S2L1 first 500 "
        "frames, TUD-Campus, TUD-Stadtmitte; ADL-Rundle-6 is MOT16-09's footage and has no "
        "images here, so it is skipped).",
        "",
        f"- Split: half-val: frames 1..L/2 of every sequence train, L/2+1..L validate. "
        f"{meta['train_objects']} training objects, {meta['validation_objects']} validation "
        "objects (pedestrians, visibility >= 0.25, consider = 1).",
        f"- Training: {json.dumps(meta['train_config'])}",
        "- Objective: the paper's L_f and L_orth, balanced by their moving averages, plus "
        f"(not in the paper) the prediction loss 1 - cos(X_hat, X_t+k) with weight "
        f"{meta['train_config'].get('prediction_weight', 0.0)} and k drawn in "
        f"1..{meta['train_config'].get('max_gap', 1)} (`train/losses.py`: L_f alone buys "
        "margin by moving the estimate away from the true appearance).",
        f"- Best epoch on validation: {meta['best_epoch']} (epoch 0 is the untrained, "
        "identity-initialised cell, whose estimate is the raw embedding).",
        f"- Backbone: {_backbone_name(meta)}, crops "
        f"{meta['crop'][0]}x{meta['crop'][1]}, parameter fingerprint "
        f"`{meta['backbone_fingerprint'][:16]}`; tracking refuses other backbone weights.",
        f"- Time of this run: {seconds:.0f} s on 2 CPU cores (embeddings from the cache; with "
        "`--cell` the memory fit alone).",
        "",
        "Validation (held-out second halves): mean cosine similarity of the estimate with the "
        "true appearance k frames later, mean margin D1 - D2 (similarity to the true object "
        "minus the best similarity to another co-present object) and appearance-only identity "
        "switches.",
        "",
    ]
    memory = meta["memory_fit"]
    lines += [
        'The appearance memory (ours, not the paper\'s; `memory="gated"`) was then fitted over '
        f"the trained cell on the training halves: {memory['steps']} full-batch Adam steps "
        f"(lr {memory['lr']}, temperature {memory['tau']}, gaps {memory['gaps']}), the cell "
        f"frozen{_market_words(memory)}; its gate reads each crop's agreement with the memory "
        "(`memory_gate_inputs`). The rows below are the fitted readout, the memory mixed with "
        "the estimate by the gap; tracking reads the memory alone by default "
        "(`--polycepta-read`; docs/results.md). The paper's cell "
        f"(the same weights, memory off) is its own row.{_gate_words(path)}",
        "",
    ]
    for gap in (f"gap{g}" for g in GAPS):
        lines += [
            f"**k = {gap[3:]}**",
            "",
            "| estimate | similarity | margin | switches / pairs |",
            "| --- | --- | --- | --- |",
            _row("Polycepta with memory (this model)", meta["validation_readout"][gap]),
            _row("Polycepta, paper's cell (memory off)", meta["validation_paper"][gap]),
            _row("backbone raw, frame t", meta["gap_baselines"]["raw"][gap]),
            _row("backbone EMA (0.9)", meta["gap_baselines"]["ema"][gap]),
            "",
        ]
    lines.append(_verdict(meta["validation_readout"], meta["gap_baselines"]))
    return "\n".join(lines) + "\n"


def _market_words(memory: dict) -> str:
    """Where the memory's objects came from, when not the annotated boxes alone."""
    words = " on the detections covering annotated people" if memory.get("boxes") == "det" else ""
    market = memory.get("market")
    if market:
        config = market["config"]
        words += (
            f" and {market['tracklets']} Market-1501 tracklets (identities "
            f"{config['identities']}, jitter {config['jitter']:g})"
        )
    return words


def _backbone_name(meta: dict) -> str:
    if meta.get("backbone", "shipped") == "shipped":
        return "the person-ReID MobileNetV3-small shipped in the package (REID_BACKBONE.md)"
    return f"MobileNetV3-small from {Path(meta['backbone']).name}"


def _verdict(model: dict, baselines: dict) -> str:
    """One sentence: per gap, whether the model switches less than the raw embedding and EMA."""
    parts = []
    for gap in (f"gap{g}" for g in GAPS):
        fewer = [
            name
            for name in ("raw", "ema")
            if model[gap]["switches"] < baselines[name][gap]["switches"]
        ]
        parts.append(f"k = {gap[3:]}: {' and '.join(fewer) or 'neither'}")
    return "Fewer appearance-only switches than: " + "; ".join(parts) + "."


def _add_gap_baselines(path: Path, objects) -> None:
    """Raw and EMA figures at every gap of the card, into the checkpoint's metadata."""
    from polycepta.appearance.checkpoint import load_polycepta, save_checkpoint

    model, meta = load_polycepta(path)
    meta["gap_baselines"] = {
        "raw": quality_report(objects, raw_estimates(objects), GAPS),
        "ema": quality_report(objects, ema_estimates(objects), GAPS),
    }
    save_checkpoint(path, model, **meta)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=data_root())
    parser.add_argument(
        "--weights", type=Path, help="backbone (default: the one shipped in the package)"
    )
    parser.add_argument("--cache-dir", type=Path)
    parser.add_argument("--out", type=Path, default=DEFAULT_MODEL)
    parser.add_argument("--cell", type=Path, help="a trained cell to start from (no training)")
    parser.add_argument(
        "--boxes",
        choices=("gt", "det"),
        default="gt",
        help="objects from the annotated boxes (gt, default) or from the public detections "
        "covering them (det; DataConfig.boxes)",
    )
    add_market_args(parser)
    add_config_args(
        parser, TrainConfig, title="defaults: the shipped preset", defaults=RECIPE.train
    )
    args = parser.parse_args()
    torch.set_num_threads(1)  # the cell is dispatch-bound: one thread is faster
    embedder = make_embedder("auto", args.weights, threads=2)
    data = load_training_data(
        [args.data], embedder, DataConfig(boxes=args.boxes, cache_dir=args.cache_dir)
    )
    if args.market is not None:
        data = add_market_tracklets(
            data, args.market, embedder, market_config_from(args), args.cache_dir
        )
        print(f"Market-1501 tracklets: {len(data.market)} (for {args.market_for})")
    config = config_from_args(args, TrainConfig, base=RECIPE.train)
    metadata = {
        "backbone_fingerprint": embedder.fingerprint,
        "crop": list(embedder.crop.size),
        "backbone": str(args.weights or "shipped"),
        "split": "half",
        "classes": [1],
        "min_visibility": 0.25,
        "sequences": data.sequences,
        "train_objects": len(data.train),
        "validation_objects": len(data.validation),
        "boxes": args.boxes,
    }
    provenance = {"boxes": args.boxes}
    if data.market:
        provenance["market"] = {
            "path": str(args.market),
            "tracklets": len(data.market),
            "for": args.market_for,
            "config": dataclasses.asdict(market_config_from(args)),
        }
    metadata.update(provenance)
    market_cell = data.market if args.market_for == "all" else []
    torch.manual_seed(config.seed)  # the cell's random initial weights, before it is built
    started = time.perf_counter()
    if args.cell is None:
        train_polycepta(
            Polycepta(PolyceptaConfig()),
            data.train + market_cell,
            data.validation,
            config,
            args.out,
            metadata,
        )
    elif args.cell.resolve() != args.out.resolve():
        shutil.copyfile(args.cell, args.out)
    add_memory_to_checkpoint(
        args.out, data.train + data.market, data.validation, RECIPE.memory, provenance=provenance
    )
    _add_gap_baselines(args.out, data.validation)
    seconds = time.perf_counter() - started
    args.out.with_suffix(".last.pt").unlink(missing_ok=True)  # only the model ships
    if args.out.resolve() != DEFAULT_MODEL.resolve():
        print(model_card(args.out, seconds))  # a candidate: leave the shipped card alone
        return
    for suffix in (".log.jsonl", ".loss.png"):  # the training log and curve go to docs/
        side = args.out.with_suffix(suffix)
        if side.exists():
            side.replace(REPO / "docs" / f"default_model{suffix}")
    card = args.out.with_name("MODEL_CARD.md")
    card.write_text(model_card(args.out, seconds))
    print(card.read_text())


if __name__ == "__main__":
    main()
