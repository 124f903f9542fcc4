"""The tracking options of `polycepta track` and `polycepta bench`, and the typed configs
they become (:class:`TrackerConfig`, :class:`AppearanceOptions`, a score rule)."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from polycepta.appearance.reading import DEFAULT_READ, READS
from polycepta.commands.common import add_backbone_args, cue_argument
from polycepta.structures import InputError, PolyceptaError
from polycepta.tracking.config import CUE_SPELLINGS, FusionConfig, ReidConfig, TrackerConfig


def _add_cue_args(p: argparse.ArgumentParser) -> None:
    """The cue to fuse with motion and the reid cue's options."""
    p.add_argument(
        "--cue",
        type=cue_argument,
        default="reid",
        metavar="{" + ",".join(CUE_SPELLINGS) + "}",
        help="what, besides box overlap, decides which detection continues which track "
        "(default reid = reid-ema: each track keeps a moving average of the person-ReID "
        "embeddings of its crops, from the backbone shipped with the package; it tracked best "
        "on the training halves. reid-last: the track's last embedding instead. polycepta: a "
        "learned per-track appearance state and memory. none: motion and overlap only, no "
        "image decoded)",
    )
    p.add_argument(
        "--reid-momentum",
        type=float,
        default=ReidConfig.momentum,
        help="--cue reid / reid-ema: weight of the old average, f <- m f + (1 - m) new "
        f"(default {ReidConfig.momentum:g}, BoT-SORT's; in [0, 1))",
    )
    p.add_argument(
        "--reid-model",
        type=Path,
        help="--cue reid: a ReID head trained by `polycepta train-reid` (its checkpoint .pt), "
        "applied to the backbone's embeddings (default: none, the backbone's embeddings as "
        "they are)",
    )
    p.add_argument(
        "--reid-onnx",
        type=Path,
        help="--cue reid: an ONNX person-ReID model of your own instead of the backbone (input "
        "(n, 3, H, W) ImageNet-normalised RGB, size read from the model; batch-1 exports "
        "run one crop per call)",
    )


def _tracker_config_help() -> str:
    fields = [f.name for f in dataclasses.fields(TrackerConfig) if f.name != "fusion"]
    fusion = [f.name for f in dataclasses.fields(FusionConfig)]
    return (
        'a JSON object overriding tracker settings, e.g. {"high_thresh": 0.6, "max_age": 60, '
        '"fusion": {"alpha": 0.9}}. Fields: '
        + ", ".join(fields)
        + "; fusion: an object of "
        + ", ".join(fusion)
        + " (defaults and meanings: polycepta.tracking.config.TrackerConfig)"
    )


def add_common_tracking_args(p: argparse.ArgumentParser, cues: bool = True) -> None:
    """Options shared by `track` and `bench` (``cues`` False: without the choice of cue and
    the reid cue's options, for a command that runs only the Polycepta cue)."""
    if cues:
        _add_cue_args(p)
    p.add_argument(
        "--model",
        type=Path,
        help="--cue polycepta: a checkpoint made by `polycepta train` (default: the model "
        "shipped with the package)",
    )
    p.add_argument(
        "--polycepta-read",
        choices=READS,
        default=DEFAULT_READ,
        help="--cue polycepta, what a track is compared with after it was missed for some "
        f"frames (default {DEFAULT_READ}: its long-term appearance memory alone, which tracked "
        "better on the training halves; readout: the memory blended with its latest "
        "appearance, the more so the shorter the gap)",
    )
    add_backbone_args(p)
    p.add_argument("--tracker-config", type=Path, metavar="FILE.json", help=_tracker_config_help())
    p.add_argument(
        "--min-score",
        type=float,
        help="drop detections whose raw score (det.txt column 7) is below this, then map the "
        "rest by --score-map (default: keep every row)",
    )
    p.add_argument(
        "--score-map",
        choices=("auto", "identity", "logistic", "constant"),
        default="auto",
        help="how det.txt scores become the tracker's confidences in [0, 1] (default auto: as "
        "they are when they already lie in [0, 1]; all 1 when they are only 0 and 1; else a "
        "logistic curve, 1 / (1 + exp(-score / scale)), with the scale chosen so that the "
        "median score maps to 0.9 when scores are too large for the plain curve (e.g. the "
        "ACF detector's margins of MOT16)). logistic: that curve with --score-scale; "
        "constant: every detection 1. The rule used is printed for every input.",
    )
    p.add_argument(
        "--score-scale",
        type=float,
        help="with --score-map logistic: the logistic takes score / scale (default 1)",
    )
    p.add_argument(
        "--decode-reduce",
        choices=("auto", "1", "2", "4"),
        default="auto",
        help="decode image-folder frames this many times smaller on each side and cut the "
        "person crops from them (faster; default auto: 2 for frames 1000 px tall or more, "
        "where HOTA on the 1080p MOT16 sequences stayed within 0.1 of full size, else 1)",
    )


def tracker_config_from(args: argparse.Namespace) -> TrackerConfig:
    """TrackerConfig defaults, overridden by --tracker-config."""
    return read_tracker_config(args.tracker_config)


def read_tracker_config(path: Path | None) -> TrackerConfig:
    """TrackerConfig defaults, overridden by the JSON file ``path`` (None: the defaults)."""
    import json

    from polycepta.fields import checked_json_values
    from polycepta.tracking.config import fusion_from_dict

    if path is None:
        return TrackerConfig()
    try:
        values = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, f"not a JSON object of TrackerConfig fields ({exc})") from None
    if not isinstance(values, dict) or not isinstance(values.get("fusion", {}), dict):
        raise InputError(path, "not a JSON object of TrackerConfig fields (fusion: an object)")
    known = {f.name for f in dataclasses.fields(TrackerConfig)}
    unknown = set(values) - known
    if unknown:
        raise InputError(path, f"unknown TrackerConfig fields {sorted(unknown)}")
    try:
        if "fusion" in values:
            values["fusion"] = fusion_from_dict(values["fusion"])
        return TrackerConfig(**checked_json_values(TrackerConfig, values))
    except (TypeError, ValueError, PolyceptaError) as exc:  # unknown fusion field, wrong type
        raise InputError(path, f"bad TrackerConfig value: {exc}") from None


def check_model_files(args: argparse.Namespace) -> None:
    """Every model file named (--model, --reid-model, --reid-onnx, --weights) exists: a
    one-line error naming it before anything is loaded."""
    for option in ("model", "reid_model", "reid_onnx", "weights"):
        path = getattr(args, option)
        if path is not None and not Path(path).is_file():
            flag = "--" + option.replace("_", "-")
            raise InputError(path, f"{flag}: no such file")


def appearance_options_from(args: argparse.Namespace):
    """The :class:`~polycepta.tracking.build.AppearanceOptions` of the cue options."""
    from polycepta.tracking.build import AppearanceOptions

    return AppearanceOptions(
        cue=args.cue,
        model=args.model,
        reid_momentum=args.reid_momentum,
        reid_model=args.reid_model,
        polycepta_read=args.polycepta_read,
        reid_onnx=args.reid_onnx,
        weights=args.weights,
        backend=args.backend,
    )


def score_rule_from(args: argparse.Namespace):
    """The --min-score / --score-map / --score-scale rule: "auto", a function of a file's raw
    scores (auto with a cut) or a ScoreRule (:func:`polycepta.io.scores.resolve_score_rule`)."""
    import functools

    from polycepta.io.scores import ScoreRule, auto_score_rule

    if args.score_scale is not None and args.score_map != "logistic":
        raise PolyceptaError("--score-scale is for --score-map logistic")
    if args.score_map == "auto":
        if args.min_score is None:
            return "auto"
        return functools.partial(auto_score_rule, min_score=args.min_score)
    scale = 1.0 if args.score_scale is None else args.score_scale
    try:
        return ScoreRule(min_score=args.min_score, transform=args.score_map, scale=scale)
    except ValueError as exc:  # a scale <= 0
        raise PolyceptaError(f"--score-scale: {exc}") from None
