"""Ship a backbone trained by ``polycepta train-reid`` in the package, with its model card.

    python bench/make_reid_backbone.py RUN/backbone.pt [--minutes M] [--scores SCORES.json]

Copies the backbone file to ``src/polycepta/models/reid_mobilenetv3_small.pt`` and writes
``src/polycepta/models/REID_BACKBONE.md`` from the metadata the training stored in it (data,
split, recipe, validation figures), the wall-clock training time and, when given, the
``polycepta eval-reid --json`` scores of the comparison backbones on the same validation split.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from polycepta.embedding.backbone import SHIPPED_BACKBONE, backbone_fingerprint, read_backbone_file

CARD = SHIPPED_BACKBONE.with_name("REID_BACKBONE.md")


def card(path: Path, minutes: float | None, scores: dict | None) -> str:
    backbone = read_backbone_file(path)
    meta = backbone.metadata
    config = meta["train_config"]
    val = meta["validation"]
    h, w = backbone.input_size
    lines = [
        "# Model card: reid_mobilenetv3_small.pt (the default backbone)",
        "",
        "MobileNetV3-small (the paper's backbone, torchvision's architecture, 576-d output) "
        "trained as a person re-identification network with `polycepta train-reid`, "
        "starting from torchvision's ImageNet weights (IMAGENET1K_V1 features, parameter "
        f"fingerprint `{meta['imagenet_fingerprint'][:16]}`).",
        "",
        "**Licence: research use only.** The weights were trained on Market-1501, whose "
        'release says: "This dataset should be used for research only. Please DO NOT '
        'distribute or use it for commercial purpose." The weights inherit that restriction. '
        "Cite L. Zheng et al., Scalable Person Re-identification: A Benchmark, ICCV 2015.",
        "",
        f"- Input: {h}x{w} (H x W) ImageNet-normalised RGB crops; output (n, 576), compared "
        "by cosine. `polycepta.load_backbone()` returns it with `input_size = "
        f"({h}, {w})`; crops follow that size unless `--crop` says otherwise.",
        f"- Architecture: last strided block at stride {backbone.last_stride} (a twice finer "
        "last feature map), BNNeck: the pooled 576-d feature then BatchNorm1d; the "
        "identity classifier used in training is not shipped.",
        f"- Data: Market-1501 `bounding_box_train`, {meta['train_identities']} identities "
        f"({meta['train_images']} crops) train"
        + (f", plus {meta['mot_identities']} MOT objects" if meta.get("mot_identities") else "")
        + f"; {len(meta['validation_identities'])} identities ({meta['validation_images']} "
        "crops) held out for validation (docs/reid.md lists them).",
        f"- Recipe: {json.dumps(config)}",
        f"- Training: {meta['epochs_trained']} epochs"
        + (f", {minutes:.0f} minutes" if minutes else "")
        + f" on {meta['machine']} (torch {meta['torch']}).",
        f"- Parameter fingerprint `{backbone_fingerprint(backbone)[:16]}`: caches and Polycepta "
        "models made with other weights are refused.",
        "",
        "Validation (held-out identities; Market-1501 protocol: gallery images of the query's "
        "identity taken by the query's camera removed):",
        "",
        "| backbone | input | Rank-1 | Rank-5 | Rank-10 | mAP |",
        "| --- | --- | --- | --- | --- | --- |",
        _row("this backbone", f"{h}x{w}", val),
    ]
    for name, row in (scores or {}).items():
        size = "x".join(str(v) for v in row["input_size"])
        lines.append(_row(name, size, row))
    return "\n".join(lines) + "\n"


def _row(name: str, size: str, v: dict) -> str:
    cells = " | ".join(f"{100 * v[k]:.1f}" for k in ("rank1", "rank5", "rank10", "mAP"))
    return f"| {name} | {size} | {cells} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("backbone", type=Path)
    parser.add_argument("--minutes", type=float)
    parser.add_argument("--scores", type=Path, help="eval-reid --json of other backbones")
    args = parser.parse_args()
    scores = json.loads(args.scores.read_text()) if args.scores else None
    shutil.copyfile(args.backbone, SHIPPED_BACKBONE)
    CARD.write_text(card(SHIPPED_BACKBONE, args.minutes, scores))
    print(CARD.read_text())


if __name__ == "__main__":
    main()
