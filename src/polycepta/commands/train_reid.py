"""``polycepta train-reid``: MobileNetV3-small trained as a person-ReID backbone."""

from __future__ import annotations

import argparse
import platform
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from polycepta.commands.options import add_config_args, config_from_args
from polycepta.devices import add_device_arg, resolve_device
from polycepta.io.mot import find_sequences
from polycepta.io.reid_folders import (
    MARKET_VALIDATION_FRACTION,
    find_train_folder,
    read_reid_folder,
)
from polycepta.structures import PolyceptaError
from polycepta.train.reid_config import ReidTrainConfig

# The training modules load torch (seconds): imported where they are used, so that building
# the command line (`polycepta --help`) does not wait for them.
if TYPE_CHECKING:
    from polycepta.train.reid_backbone import ReidData


def add_parser(sub) -> None:
    p = sub.add_parser(
        "train-reid",
        help="train MobileNetV3-small as a person-ReID backbone (Market-1501 layout)",
        description=(
            "Train the whole MobileNetV3-small from ImageNet weights on identity-labelled "
            "crops in Market-1501 naming (PPPP_cCsS_FFFFFF_BB.jpg). A fixed set of "
            "identities is held out for validation (Rank-1/5/10, mAP, Market protocol). "
            "Writes OUT (a backbone file for --weights), OUT.log.jsonl, OUT.png and "
            "OUT.resume.pt after every epoch."
        ),
    )
    p.add_argument(
        "data", type=Path, help="Market-style root (with bounding_box_train/) or image folder"
    )
    p.add_argument("--out", type=Path, required=True, help="backbone file to write")
    p.add_argument(
        "--weights",
        type=Path,
        help="ImageNet MobileNetV3-small weights to start from (default: "
        "$POLYCEPTA_BACKBONE_WEIGHTS or the user cache folder)",
    )
    p.add_argument(
        "--validation-fraction",
        type=float,
        default=MARKET_VALIDATION_FRACTION,
        help="share of identities held out (default: 0.133, 100 of Market-1501's 751)",
    )
    p.add_argument(
        "--max-identities",
        type=int,
        help="train on the first N training identities only (quick checks)",
    )
    p.add_argument(
        "--mot",
        type=Path,
        nargs="+",
        default=[],
        metavar="SEQ_OR_DATASET",
        help="also train on the ground-truth pedestrians of these MOTChallenge sequences "
        "(first halves only, one crop per 0.5 s; each object is one more identity)",
    )
    p.add_argument("--resume", action="store_true", help="continue OUT.resume.pt")
    p.add_argument("--threads", type=int, help="torch threads (default: torch's choice)")
    add_device_arg(p, "where the network trains and validates")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_config_args(p, ReidTrainConfig, skip={"augment"})
    p.set_defaults(run=run)


def read_training_data(
    folder: Path,
    size: tuple[int, int],
    validation_fraction: float,
    max_identities: int | None = None,
    progress: bool = True,
    mot: list[Path] | None = None,
) -> tuple[ReidData, dict]:
    """Crops and labels of a ReID folder split into training and held-out identities, plus
    the identities of MOT sequences' training halves when ``mot`` names any."""
    from polycepta.train.reid_backbone import ReidData
    from polycepta.train.reid_data import (
        held_out_split,
        identity_labels,
        load_crops,
        mot_identity_crops,
    )

    train, val = held_out_split(read_reid_folder(find_train_folder(folder)), validation_fraction)
    held_out = np.unique(val.query.person)
    if max_identities is not None:
        keep = train.identities()[:max_identities]
        train = train.subset(np.isin(train.person, keep))
    if len(train.identities()) < 2 or len(held_out) < 2:
        raise PolyceptaError(
            f"{folder}: need at least 2 training and 2 validation identities, got "
            f"{len(train.identities())} and {len(held_out)}"
        )
    labels = identity_labels(train)
    crops = load_crops(train.paths, size, progress)
    mot_names: list[str] = []
    if mot:
        folders = [f for path in mot for f in find_sequences(path)]
        mot_crops, mot_labels, mot_names = mot_identity_crops(folders, size, progress=progress)
        crops = np.concatenate([crops, mot_crops])
        labels = np.concatenate([labels, mot_labels + labels.max() + 1])
    data = ReidData(
        crops=crops,
        labels=labels,
        val=val,
        val_query_crops=load_crops(val.query.paths, size, progress),
        val_gallery_crops=load_crops(val.gallery.paths, size, progress),
    )
    summary = {
        "data": str(folder),
        "train_identities": len(train.identities()),
        "train_images": len(train),
        "mot_identities": len(mot_names),
        "mot_images": len(labels) - len(train),
        "validation_identities": [int(i) for i in held_out],
        "validation_images": len(val.query) + len(val.gallery),
        "validation_queries": len(val.query),
    }
    return data, summary


def run(args: argparse.Namespace) -> int:
    import torch

    from polycepta.embedding.backbone import backbone_fingerprint, load_imagenet_backbone
    from polycepta.train.reid_backbone import train_reid_backbone

    if args.threads:
        torch.set_num_threads(args.threads)
    config = config_from_args(args, ReidTrainConfig, skip={"augment"})
    device = resolve_device(args.device)  # a missing GPU fails before the data is read
    if args.out.exists() and not args.resume and args.out.is_dir():
        raise PolyceptaError(f"--out {args.out} is a folder; name the backbone file to write")
    imagenet = load_imagenet_backbone(args.weights)
    data, summary = read_training_data(
        args.data, config.input_size, args.validation_fraction, args.max_identities,
        progress=not args.no_progress, mot=args.mot,
    )  # fmt: skip
    metadata = {
        **summary,
        "imagenet_fingerprint": backbone_fingerprint(imagenet),
        "torch": torch.__version__,
        "machine": f"{platform.machine()}, {torch.get_num_threads()} threads, {device}",
    }
    print(
        f"training on {summary['train_identities']} identities ({summary['train_images']} "
        f"images) + {summary['mot_identities']} MOT objects ({summary['mot_images']} crops); "
        f"validating on {len(summary['validation_identities'])} held-out identities "
        f"({summary['validation_queries']} queries)"
    )
    history = train_reid_backbone(
        imagenet, data, config, args.out, metadata, resume=args.resume,
        progress=not args.no_progress, device=device,
    )  # fmt: skip
    if history:
        last = history[-1]
        print(
            f"wrote {args.out}: validation Rank-1 {100 * last['val_rank1']:.1f}%, Rank-5 "
            f"{100 * last['val_rank5']:.1f}%, mAP {100 * last['val_mAP']:.1f}% after "
            f"{last['epoch']} epochs"
        )
    return 0
