"""`polycepta train`: train Polycepta (or the frame-wise ReID baseline) on sequences."""

from __future__ import annotations

import argparse
from pathlib import Path

from polycepta.commands.common import add_embedding_args, add_market_args, market_config_from
from polycepta.commands.options import add_config_args, config_from_args, shown_options
from polycepta.devices import add_device_arg
from polycepta.train.config import MemoryFitConfig, TrainConfig
from polycepta.train.presets import PRESETS, preset


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="train a Polycepta model (or the ReID baseline) on MOTChallenge sequences",
        description=(
            "Train on the ground-truth tracks of sequences (MOTChallenge folders or dataset "
            "roots). Embeddings come from the frozen MobileNetV3-small backbone through the "
            "embedding cache, so the backbone runs once per box (--finetune-backbone trains it "
            "too, from crops). With the default half split "
            "the second half of every sequence validates each epoch, against the raw embedding "
            "and its moving average; the best epoch is kept. Beside OUT it writes OUT.log.jsonl "
            "(one line per epoch), OUT.loss.png and OUT.last.pt (for --resume)."
        ),
    )
    p.add_argument("data", nargs="+", type=Path, metavar="DATA", help="sequence folders or roots")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("polycepta_model.pt"),
        help="checkpoint (default: ./polycepta_model.pt)",
    )
    p.add_argument(
        "--model",
        choices=("polycepta", "reid"),
        default="polycepta",
        help="polycepta (default) or the frame-wise ReID baseline (a head trained with L_f, "
        "symmetric if asked, on the same pairs; the recurrent cell's window, tau_h, L_orth, "
        "state erasure and prediction loss do not apply to it)",
    )
    p.add_argument(
        "--split",
        choices=("half", "none"),
        default="half",
        help="half: validate on the second half of every sequence",
    )
    p.add_argument(
        "--classes",
        type=int,
        nargs="*",
        default=[1],
        help="MOTChallenge classes to learn from (default 1, pedestrian; none = all)",
    )
    p.add_argument(
        "--min-visibility",
        type=float,
        default=0.25,
        help="ground-truth boxes less visible than this are not trained on (default 0.25)",
    )
    p.add_argument(
        "--boxes",
        choices=("gt", "det"),
        default="gt",
        help="gt: the annotated boxes (default); det: the public detections that cover an "
        "annotated person (IoU >= 0.5), labelled with its identity: the crops a tracker sees",
    )
    p.add_argument("--no-vrr", action="store_true", help="ablation: no Visual Relational Reasoning")
    p.add_argument("--no-gate", action="store_true", help="ablation: additive update, no U-gate")
    p.add_argument(
        "--memory",
        choices=("none", "gated"),
        help="none: the paper's cell; gated (ours): then fit a full-width appearance memory "
        "beside the trained cell (its gate and gap readout; cell frozen) for association at "
        "gaps 1-30 (default: gated with a preset that fits one, else none)",
    )
    p.add_argument(
        "--correlation",
        action="store_true",
        help="VRR as a true circular cross-correlation (conjugate spectrum)",
    )
    add_embedding_args(p)
    add_device_arg(
        p,
        "where the backbone embeds the training crops and, with --finetune-backbone, trains "
        "(the cell trains on the CPU: a few small operators per step)",
    )
    add_market_args(p)
    p.add_argument("--resume", action="store_true", help="continue from OUT.last.pt")
    p.add_argument(
        "--finetune-backbone",
        action="store_true",
        help="train the backbone too, end to end from crops (the crops of every training and "
        "validation box are cut once and kept in memory, about 100 kB each at 256x128); the "
        "checkpoint then carries the trained blocks and `track` uses them",
    )
    p.add_argument(
        "--finetune-blocks",
        type=int,
        default=None,
        metavar="N",
        help="with --finetune-backbone: train only the last N of the backbone's 13 feature "
        "modules (default: all of them)",
    )
    p.add_argument(
        "--backbone-lr",
        type=float,
        default=1e-4,
        help="with --finetune-backbone: learning rate of the backbone's weights (default 1e-4)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        help="a named recipe: its training settings replace the defaults below (options given "
        "still win) and its memory fit follows; "
        + "; ".join(f"{name}: {_described(recipe)}" for name, recipe in PRESETS.items()),
    )
    add_config_args(p, TrainConfig, title="defaults, unless --preset sets them")
    p.set_defaults(run=run)


def _described(recipe) -> str:
    fit = ", then the memory fit" if recipe.memory else ""
    return (shown_options(recipe.changes()) or "the defaults") + fit


def train_settings(args: argparse.Namespace) -> tuple[TrainConfig, MemoryFitConfig | None]:
    """The training config (the preset's or the defaults, under the options given) and the
    memory fit to run after it (None: none)."""
    recipe = preset(args.preset) if args.preset else None
    config = config_from_args(args, TrainConfig, base=recipe.train if recipe else None)
    memory = args.memory or ("gated" if recipe and recipe.memory else "none")
    if memory == "none":
        return config, None
    return config, (recipe.memory if recipe and recipe.memory else MemoryFitConfig())


def run(args: argparse.Namespace) -> int:
    import math
    import time

    import torch

    config, memory = _checked_settings(args)
    progress = not args.quiet
    embedder, data = _training_data(args, progress)
    metadata = _metadata(args, embedder, data)
    print(
        f"training objects: {len(data.train)}, validation objects: {len(data.validation)}"
        + (
            f", Market-1501 tracklets: {len(data.market)} (for {args.market_for})"
            if data.market
            else ""
        )
    )
    backbone = None
    if args.finetune_backbone:
        backbone = _backbone_training(args, data, progress)
        metadata["base_backbone_fingerprint"] = embedder.fingerprint
    started = time.perf_counter()
    # Initial parameters are drawn from torch's global generator: seed it here, so that --seed
    # alone decides the run (two runs in one process used to start from different weights).
    torch.manual_seed(config.seed)
    history = _train_model(args, config, data, metadata, backbone, progress)
    if memory is not None:
        _fit_memory(args.out, data, memory, progress)
    elif data.market and args.market_for == "memory":
        print("note: --market without a memory fit: the tracklets were not used")
    from polycepta.appearance.checkpoint import read_checkpoint

    kept = read_checkpoint(args.out)["metadata"]["best_epoch"]  # what the trainer kept
    best = next(e for e in history if e.epoch == kept)
    chosen = (
        f"best epoch {best.epoch} (validation score {best.score:.4f})"
        if data.validation and not math.isnan(best.score)
        else f"no usable validation score: the last epoch, {best.epoch}, kept"
    )
    print(f"trained {config.epochs} epochs in {time.perf_counter() - started:.1f} s; {chosen}; "
          f"wrote {args.out}")  # fmt: skip
    _print_report("estimates", best.validation)
    if best.backbone_raw:
        _print_report("trained backbone's frame-t embedding", best.backbone_raw)
    return 0


def _checked_settings(args: argparse.Namespace):
    """(TrainConfig, MemoryFitConfig or None) of ``args``, refusing combinations that cannot
    run before any data is read."""
    from polycepta.structures import PolyceptaError

    if args.finetune_backbone and args.model == "reid":
        raise PolyceptaError(
            "--finetune-backbone trains Polycepta's backbone; not with --model reid"
        )
    if args.resume and args.model == "reid":
        raise PolyceptaError("--resume continues a Polycepta run; the ReID head starts afresh")
    if args.finetune_blocks is not None and not args.finetune_backbone:
        raise PolyceptaError("--finetune-blocks needs --finetune-backbone")
    if args.market is not None and args.finetune_backbone:
        raise PolyceptaError(
            "--market gives embeddings of a frozen backbone; not with --finetune-backbone"
        )
    config, memory = train_settings(args)
    if memory is not None and (args.finetune_backbone or args.model == "reid"):
        raise PolyceptaError(
            "a memory fit (--memory gated, or the preset's) goes over a Polycepta cell on a "
            "frozen backbone; add --memory none"
        )
    return config, memory


def _train_model(args: argparse.Namespace, config, data, metadata, backbone, progress):
    """Train the ReID head or the Polycepta cell; returns the epoch logs."""
    from polycepta.appearance.model import Polycepta, PolyceptaConfig
    from polycepta.appearance.reid import ReidHead
    from polycepta.train.loop import train_polycepta
    from polycepta.train.reid import train_reid

    if args.model == "reid":
        return train_reid(
            ReidHead(),
            data.train + (data.market if args.market_for == "all" else []),
            data.validation,
            config,
            args.out,
            metadata,
            progress=progress,
        )
    cell = PolyceptaConfig(
        use_vrr=not args.no_vrr, use_update_gate=not args.no_gate, vrr_correlation=args.correlation
    )
    return train_polycepta(
        Polycepta(cell),
        data.train + (data.market if args.market_for == "all" else []),
        data.validation,
        config,
        args.out,
        metadata,
        resume=args.resume,
        progress=progress,
        backbone=backbone,
    )


def _training_data(args: argparse.Namespace, progress: bool):
    """The embedder and the training and validation objects of ``args.data``."""
    from polycepta.data.sequences import ObjectFilter
    from polycepta.embedding.crops import CropConfig
    from polycepta.embedding.embedder import make_embedder
    from polycepta.train.dataset import DataConfig, add_market_tracklets, load_training_data

    embedder = make_embedder(
        args.backend,
        args.weights,
        (CropConfig(*args.crop) if args.crop else None),
        threads=2,
        device=args.device,
    )
    data_config = DataConfig(
        split=args.split,
        boxes=args.boxes,
        object_filter=ObjectFilter(
            classes=tuple(args.classes) or None, min_visibility=args.min_visibility
        ),
        cache_dir=args.cache_dir,
    )
    data = load_training_data(args.data, embedder, data_config, progress=progress)
    if args.market is not None:
        data = add_market_tracklets(
            data, args.market, embedder, market_config_from(args), args.cache_dir, progress
        )
    return embedder, data


def _metadata(args: argparse.Namespace, embedder, data) -> dict:
    return {
        "backbone_fingerprint": embedder.fingerprint,
        "crop": list(embedder.crop.size),
        "split": args.split,
        "classes": list(args.classes),
        "min_visibility": args.min_visibility,
        "sequences": data.sequences,
        "train_objects": len(data.train),
        "validation_objects": len(data.validation),
        "boxes": args.boxes,
        **_market_metadata(args, data),
    }


def _market_metadata(args: argparse.Namespace, data) -> dict:
    """Where the Market-1501 tracklets came from, if any (the checkpoint's provenance)."""
    import dataclasses

    if not data.market:
        return {}
    return {
        "market": {
            "path": str(args.market),
            "tracklets": len(data.market),
            "for": args.market_for,
            "config": dataclasses.asdict(market_config_from(args)),
        }
    }


def _fit_memory(out: Path, data, memory: MemoryFitConfig, progress: bool) -> None:
    """The memory (ours) fitted on the training objects over the best cell, in ``out``."""
    from polycepta.train.memory_fit import add_memory_to_checkpoint

    report = add_memory_to_checkpoint(
        out, data.train + data.market, data.validation, memory, progress
    )
    if report:
        _print_report("memory readout for each gap", report)


def _print_report(title: str, report: dict) -> None:
    print(f"  {title}:")
    for key, v in report.items():
        print(
            f"    {key}: similarity {v['similarity']:.4f}  margin {v['margin']:.4f}  "
            f"switches {v['switches']}/{v['pairs']}"
        )


def _backbone_training(args: argparse.Namespace, data, progress: bool):
    """The trainable backbone and the crops of every training and validation appearance."""
    from polycepta.devices import resolve_device
    from polycepta.embedding.backbone import load_backbone
    from polycepta.embedding.crops import CropConfig
    from polycepta.train.finetune import BackboneTraining, TrainableBackbone, appearance_crops

    backbone = load_backbone(args.weights)
    crop = CropConfig(*args.crop) if args.crop else CropConfig(*backbone.input_size)
    folders = {record["name"]: record["path"] for record in data.sequences}
    return BackboneTraining.from_crops(
        TrainableBackbone(backbone.to(resolve_device(args.device)), args.finetune_blocks),
        appearance_crops(data.train, folders, crop, progress),
        appearance_crops(data.validation, folders, crop, progress),
        lr=args.backbone_lr,
        progress=progress,
    )
