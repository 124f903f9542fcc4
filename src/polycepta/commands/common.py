"""Options several commands share."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_backbone_args(p: argparse.ArgumentParser) -> None:
    """Backbone weights and runtime (every command that embeds crops)."""
    p.add_argument(
        "--weights",
        type=Path,
        help="backbone: a train-reid backbone file or MobileNetV3-small ImageNet weights "
        "(.pt/.pth); default $POLYCEPTA_BACKBONE_WEIGHTS, else the person-ReID backbone "
        "shipped with the package",
    )
    p.add_argument(
        "--backend",
        choices=("auto", "torch", "onnx"),
        default="auto",
        help="backbone runtime (auto: onnxruntime when installed)",
    )


def add_embedding_args(p: argparse.ArgumentParser) -> None:
    """Backbone weights, runtime, crop size and embedding cache (train, study)."""
    add_backbone_args(p)
    p.add_argument(
        "--crop",
        type=int,
        nargs=2,
        metavar=("H", "W"),
        help="crop size fed to the backbone (default: the size its weights were trained for, "
        "128 64 for the shipped backbone, 256 128 for ImageNet weights)",
    )
    p.add_argument(
        "--cache-dir", type=Path, help="embedding cache folder (default: the user cache folder)"
    )
