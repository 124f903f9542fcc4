"""Shared fixtures: the real data root and a small synthetic MOTChallenge sequence."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def data_root() -> Path:
    """``$POLYCEPTA_DATA``, else ``<repo>/../shared/data``."""
    return Path(os.environ.get("POLYCEPTA_DATA") or REPO.parent / "shared" / "data")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Root of the real MOTChallenge data; skips the test when it is not there."""
    root = data_root()
    if not root.is_dir():
        pytest.skip(f"real data not found at {root} (set POLYCEPTA_DATA to its folder)")
    return root


@pytest.fixture(scope="session")
def synthetic_sequence(tmp_path_factory) -> Path:
    """A small synthetic MOTChallenge sequence folder (30 frames, 320x240), written once."""
    from polycepta.data.synthetic import SyntheticConfig, write_sequence

    config = SyntheticConfig(name="SYN-TEST", n_frames=30, width=320, height=240, seed=7)
    return write_sequence(tmp_path_factory.mktemp("synthetic"), config)


def weights_path() -> Path:
    """The MobileNetV3-small weights of ``../shared/weights`` (may not exist)."""
    return data_root().parent / "weights" / "mobilenet_v3_small_features_imagenet1k_v1.pt"


@pytest.fixture(scope="session")
def shared_weights() -> Path:
    """The real backbone weights; skips the test when they are not there."""
    path = weights_path()
    if not path.is_file():
        pytest.skip(f"backbone weights not found at {path}")
    return path
