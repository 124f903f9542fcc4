"""Options several commands share."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_backbone_args(p: argparse.ArgumentParser) -> None:
    """Backbone weights and runtime (every command that embeds crops)."""
    p.add_argument(
        "--weights",
        type=Path,
        help="MobileNetV3-small weights (.pt/.pth); default "
        "$POLYCEPTA_BACKBONE_WEIGHTS or the user cache folder",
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
        default=[256, 128],
        help="crop size fed to the backbone (default 256 128)",
    )
    p.add_argument(
        "--cache-dir", type=Path, help="embedding cache folder (default: the user cache folder)"
    )
