"""``polycepta eval-reid``: Rank-1/5/10 and mAP of backbones on a ReID query/gallery split."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from polycepta.io.reid_folders import (
    MARKET_VALIDATION_FRACTION,
    find_reid_split,
    find_train_folder,
    read_reid_folder,
)
from polycepta.structures import PolyceptaError

# The backbone and scoring modules load torch (seconds): imported where they are used, so
# that building the command line (`polycepta --help`) does not wait for them.


def add_parser(sub) -> None:
    p = sub.add_parser(
        "eval-reid",
        help="ReID scores (Rank-1/5/10, mAP, CMC plot) of backbones on a query/gallery split",
        description=(
            "Rank every query against the gallery (cosine), removing gallery images of the same "
            "identity and camera (Market-1501 protocol). With no model option, scores the "
            "backbone shipped with the package."
        ),
    )
    p.add_argument(
        "data",
        type=Path,
        help="QUERY_DIR (with GALLERY_DIR), a Market-style root with query/ and "
        "bounding_box_test/, or with --held-out a training folder",
    )
    p.add_argument("gallery", type=Path, nargs="?", help="GALLERY_DIR when DATA is QUERY_DIR")
    p.add_argument(
        "--held-out",
        action="store_true",
        help="score the identities train-reid holds out of a training folder (validation)",
    )
    p.add_argument(
        "--weights",
        type=Path,
        action="append",
        default=[],
        help="a backbone file (train-reid) or ImageNet MobileNetV3-small weights; repeatable",
    )
    p.add_argument(
        "--reid-onnx", type=Path, action="append", default=[], help="an ONNX ReID model; repeatable"
    )
    p.add_argument("--shipped", action="store_true", help="also score the shipped backbone")
    p.add_argument("--plot", type=Path, help="write the CMC curves to this PNG")
    p.add_argument("--json", type=Path, help="write the scores to this JSON file")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(run=run)


def _label(path: Path, paths: list[Path]) -> str:
    """The file name, or folder/name where two files share a name (run1/backbone.pt)."""
    clash = sum(p.name == path.name for p in paths) > 1
    return f"{path.parent.name}/{path.name}" if clash else path.name


def _models(args) -> list[tuple[str, object]]:
    from polycepta.embedding.backbone import load_backbone

    models: list[tuple[str, object]] = []
    if args.shipped or not (args.weights or args.reid_onnx):
        models.append(("shipped backbone", load_backbone()))
    paths = [*args.weights, *args.reid_onnx]
    models += [(_label(path, paths), load_backbone(path)) for path in args.weights]
    if args.reid_onnx:
        from polycepta.embedding.onnx_reid import OnnxReidEmbedder

        models += [(_label(p, paths), OnnxReidEmbedder(p)) for p in args.reid_onnx]
    return models


def _split(args):
    from polycepta.train.reid_data import held_out_split

    if not args.held_out:
        return find_reid_split(args.data, args.gallery)
    if args.gallery is not None:
        raise PolyceptaError("--held-out takes one training folder, not a gallery")
    _, split = held_out_split(
        read_reid_folder(find_train_folder(args.data)), MARKET_VALIDATION_FRACTION
    )
    return split


def run(args: argparse.Namespace) -> int:
    from polycepta.embedding.reid_eval import plot_cmc, score_split
    from polycepta.train.reid_data import load_crops

    for target in (args.plot, args.json):
        if target is not None and target.is_dir():
            raise PolyceptaError(f"{target} is a folder; name the file to write")
    split = _split(args)
    models = _models(args)
    crops: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    results = {}
    progress = not args.no_progress
    for name, model in models:
        size = tuple(model.input_size)
        if size not in crops:
            crops[size] = (
                load_crops(split.query.paths, size, progress),
                load_crops(split.gallery.paths, size, progress),
            )
        results[name] = (size, score_split(model, split, *crops[size], progress=progress))
    print(f"{len(split.query)} queries, {len(split.gallery)} gallery images")
    print(f"{'model':<40} {'input':>8} {'Rank-1':>7} {'Rank-5':>7} {'Rank-10':>7} {'mAP':>6}")
    for name, (size, s) in results.items():
        ranks = " ".join(f"{100 * s.rank(k):>7.1f}" for k in (1, 5, 10))
        print(f"{name[-40:]:<40} {size[0]:>4}x{size[1]:<3} {ranks} {100 * s.mean_ap:>6.1f}")
    if args.plot:
        print(f"wrote {plot_cmc(args.plot, {n: r[1] for n, r in results.items()})}")
    if args.json:
        payload = {n: {"input_size": list(r[0]), **r[1].as_dict()} for n, r in results.items()}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(payload, indent=1) + "\n")
    return 0
