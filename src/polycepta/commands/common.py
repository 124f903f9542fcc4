"""Options several commands share."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_embedding_args(p: argparse.ArgumentParser) -> None:
    """Backbone weights, runtime, crop size and embedding cache (train, study)."""
    p.add_argument("--weights", type=Path, help="backbone weights (.pt/.pth)")
    p.add_argument(
        "--backend",
        choices=("auto", "torch", "onnx"),
        default="auto",
        help="backbone runtime (auto: onnxruntime when installed)",
    )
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
