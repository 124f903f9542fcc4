"""Options several commands share."""

from __future__ import annotations

import argparse
import contextlib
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


def add_pool_args(p: argparse.ArgumentParser, task: str) -> None:
    """--workers and --ray-address: ``task`` (one input, one row) per worker at a time."""
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        metavar="N",
        help=f"run N at once, one {task} per task, each worker a process that loads what the "
        "tasks share once, on a local Ray instance started for the run (default 1: one after "
        "another in this process, without Ray; more needs pip install 'polycepta[ray]')",
    )
    p.add_argument(
        "--ray-address",
        metavar="ADDRESS",
        help="run the workers on an existing Ray cluster (auto, HOST:6379 or "
        "ray://HOST:10001) instead of a local instance; the data and outputs must be on a "
        "file system every machine sees (default: none)",
    )


def pool_from(args: argparse.Namespace):
    """The :class:`~polycepta.runs.engine.PoolConfig` of --workers / --ray-address; a missing
    Ray is a one-line error here, before anything loads."""
    from polycepta.runs.engine import PoolConfig, check_reachable, require_ray

    pool = PoolConfig(workers=args.workers, address=args.ray_address)
    if pool.uses_ray:
        require_ray()
    if pool.address is not None:
        check_reachable(pool.address)
    return pool


def check_output_folder(path: Path, what: str = "--out") -> None:
    """Fail before any work when ``path`` cannot become a folder we can write in: it is a
    file, or it (or the nearest existing parent) is not writable."""
    import os

    from polycepta.structures import PolyceptaError

    if path.exists() and not path.is_dir():
        raise PolyceptaError(f"{what} {path} is a file; name a folder")
    existing = path
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise PolyceptaError(f"{what} {path}: cannot write in {existing}")


def check_output_file(path: Path, what: str = "--out") -> None:
    """Fail before any work when the file ``path`` cannot be written."""
    from polycepta.structures import PolyceptaError

    if path.is_dir():
        raise PolyceptaError(f"{what} {path} is a folder; name a file")
    try:
        check_output_folder(path.parent, what)
    except PolyceptaError as exc:
        raise PolyceptaError(f"cannot write {path}: {exc}") from None


def cue_argument(spelling: str) -> str:
    """--cue: any spelling of :func:`polycepta.tracking.config.parse_cue`, with its error."""
    from polycepta.structures import PolyceptaError
    from polycepta.tracking.config import parse_cue

    try:
        parse_cue(spelling)
    except PolyceptaError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return spelling


def add_market_args(p: argparse.ArgumentParser) -> None:
    """Market-1501 tracklets as more training objects (ours, issue 13: train, and
    bench/make_default_model.py): --market DIR, --market-for, and one --market-FIELD option
    per :class:`~polycepta.data.market_tracklets.TrackletConfig` field."""
    from polycepta.commands.options import add_config_args
    from polycepta.data.market_tracklets import TrackletConfig

    g = p.add_argument_group(
        "Market-1501 tracklets (ours): one identity's crops by camera, sequence and frame form "
        "a tracklet; a change of camera is a re-appearance after a long gap"
    )
    g.add_argument(
        "--market",
        type=Path,
        metavar="DIR",
        help="a Market-style folder (bounding_box_train, or a root holding it) whose "
        "identities join the training objects (default: none)",
    )
    g.add_argument(
        "--market-for",
        choices=("memory", "all"),
        default="memory",
        help="memory: only the appearance memory's fit learns from them; all: the cell's "
        "training too (default: memory)",
    )
    add_config_args(p, TrackletConfig, title="with --market", prefix="market")


def market_config_from(args: argparse.Namespace):
    """The :class:`~polycepta.data.market_tracklets.TrackletConfig` of the --market-* options."""
    from polycepta.commands.options import config_from_args
    from polycepta.data.market_tracklets import TrackletConfig

    return config_from_args(args, TrackletConfig, prefix="market")


@contextlib.contextmanager
def writing(path: Path):
    """Turn an OSError while writing ``path`` (its folder is a file, no permission, disk
    full) into a one-line error."""
    from polycepta.structures import PolyceptaError

    try:
        yield
    except OSError as exc:
        raise PolyceptaError(f"cannot write {path}: {exc.strerror or exc}") from None
