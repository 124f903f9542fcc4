"""Where the bench scripts find the shared data and weights (the package knows no data path):
``$POLYCEPTA_DATA``, else ``<repo>/../shared/data``; weights sit beside it in ``weights/``."""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MOBILENET_WEIGHTS = "mobilenet_v3_small_features_imagenet1k_v1.pt"


def data_root() -> Path:
    """The MOTChallenge / KITTI data root."""
    return Path(os.environ.get("POLYCEPTA_DATA") or REPO.parent / "shared" / "data")


def shared_root() -> Path:
    """The folder above the data root (``benchmarks/``, ``weights/``)."""
    return data_root().parent


def weights_file(name: str = MOBILENET_WEIGHTS) -> Path:
    return shared_root() / "weights" / name
