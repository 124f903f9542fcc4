"""Shared fixtures: the real data root and a small synthetic MOTChallenge sequence."""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def data_root() -> Path:
    """``$POLYCEPTA_DATA``, else ``<repo>/../shared/data``."""
    return Path(os.environ.get("POLYCEPTA_DATA") or REPO.parent / "shared" / "data")


def import_bench(name: str):
    """Yield the bench script ``bench/NAME.py`` as a module; bench/ is on sys.path only
    meanwhile (the scripts import their siblings, e.g. ``paths``). For module fixtures."""
    sys.path.insert(0, str(REPO / "bench"))
    try:
        yield importlib.import_module(name)
    finally:
        sys.path.remove(str(REPO / "bench"))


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


@pytest.fixture(scope="module")
def pretrained(shared_weights):
    """The real MobileNetV3-small backbone, loaded once per module."""
    from polycepta.embedding.backbone import load_backbone

    return load_backbone(shared_weights)


def error_of(call, *args, **kwargs):
    """The InputError that ``call(*args, **kwargs)`` raises (the test fails if it raises none)."""
    from polycepta.structures import InputError

    with pytest.raises(InputError) as caught:
        call(*args, **kwargs)
    return caught.value


@pytest.fixture
def restore_torch_threads():
    """The embedders set torch's process-wide thread count; give the next tests theirs back."""
    import torch

    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def random_backbone(monkeypatch):
    """`polycepta track --cue reid|polycepta` (and what builds on its options) with a
    random-init backbone, small crops and one thread: it only has to run, not to see well."""
    import dataclasses

    import polycepta.commands.track as track_command
    from polycepta.embedding.crops import CropConfig

    original = track_command.appearance_options_from

    def options(args):
        return dataclasses.replace(
            original(args),
            random_backbone=True,
            backend="torch",
            crop=CropConfig(64, 32),
            threads=1,
        )

    monkeypatch.setattr(track_command, "appearance_options_from", options)
