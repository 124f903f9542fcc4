"""`polycepta track`: run the tracker over sequences, a dataset or a video.

Everything the user gave is checked (output paths, --tracker-config, model files, the inputs
and their detections) before the backbone or any model is loaded; then each input is tracked
by :func:`polycepta.commands.track_one.track_input`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from polycepta.commands.common import check_output_file, check_output_folder
from polycepta.commands.track_args import (
    add_common_tracking_args,
    appearance_options_from,
    check_model_files,
    score_rule_from,
    tracker_config_from,
)
from polycepta.structures import PolyceptaError
from polycepta.tracking.config import parse_cue

__all__ = ["add_common_tracking_args", "add_parser", "run", "score_rule_from"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "track",
        help="track one sequence, every sequence of a dataset, or a video",
        description=(
            "Tracking-by-detection: a Kalman filter predicts each track's box, and each frame's "
            "detections are matched to tracks by box overlap fused with an appearance cue "
            "(--cue). Writes MOTChallenge result files (frame,id,left,top,width,height,score,"
            "-1,-1,-1). SEQ_OR_DATASET is a sequence folder, a dataset root (every folder with "
            "a seqinfo.ini below it) or a video file (with --det or --detector)."
        ),
    )
    p.add_argument(
        "source",
        type=Path,
        metavar="SEQ_OR_DATASET",
        help="a MOTChallenge sequence folder (seqinfo.ini, img1/, det/det.txt), a dataset root "
        "(every sequence below it) or a video file (.mp4, .avi, .mov, .mkv, ... or any "
        "format OpenCV reads)",
    )
    p.add_argument(
        "--det",
        type=Path,
        help="detections file in MOTChallenge det.txt rows (default: each sequence's "
        "det/det.txt)",
    )
    p.add_argument(
        "--detector",
        type=Path,
        metavar="FILE.onnx",
        help="for a video without --det: an ONNX detector run on every frame, persons (COCO "
        "class 0) kept; YOLOv8/v11 (1, 4+nc, N) or YOLOv5/v7 (1, N, 5+nc) outputs",
    )
    p.add_argument(
        "--detector-min-score",
        type=float,
        default=0.25,
        help="for a video: drop detections the detector scores below this (default 0.25)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("results"),
        help="result folder (<SEQ>.txt each), or a .txt file for one sequence (default: ./results)",
    )
    p.add_argument(
        "--render",
        type=Path,
        help="also draw the tracks: a folder of frames, or a .mp4/.gif file "
        "(for a dataset: a folder, one video per sequence)",
    )
    p.add_argument(
        "--diagnostics",
        type=Path,
        help="CSV of every match: motion cost, appearance similarity, fused cost and, for "
        "--cue polycepta, how much the track's appearance state changed (its mean update gate "
        "in [0, 1]); for a dataset: a folder, one SEQUENCE.csv per sequence",
    )
    add_common_tracking_args(p)
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from polycepta.commands.track_one import RunOptions, track_input

    # Cheap checks first: torch and the models load only once every input is known good.
    config = tracker_config_from(args)
    check_model_files(args)
    _check_outputs(args)
    inputs = _load_inputs(args, parse_cue(args.cue)[0])
    plans = _output_plans(args, [item.name for item in inputs])
    options = appearance_options_from(args)
    from polycepta.tracking.build import TrackerFactory  # torch: after the input checks

    factory = TrackerFactory(config, options)  # loads the backbone and the model once
    run_options = RunOptions(
        progress=not args.quiet,
        decode_reduce=None if args.decode_reduce == "auto" else int(args.decode_reduce),
        label=f"polycepta ({args.cue})",
    )
    for item, plan in zip(inputs, plans, strict=True):
        track_input(item, factory, plan, run_options)
    return 0


def _load_inputs(args: argparse.Namespace, cue: str) -> list:
    from polycepta.commands.track_inputs import InputOptions, load_inputs

    options = InputOptions(
        det=args.det,
        detector=args.detector,
        detector_min_score=args.detector_min_score,
        score_rule=score_rule_from(args),
        needs_frames=cue != "none",
        render=args.render is not None,
    )
    return load_inputs(args.source, options)


def _output_plans(args: argparse.Namespace, names: list[str]) -> list:
    """One :class:`~polycepta.commands.track_one.OutputPlan` per input (named ``names``)."""
    from polycepta.commands.track_one import OutputPlan

    single_file = args.out.suffix == ".txt"
    if single_file and len(names) > 1:
        raise PolyceptaError(f"--out {args.out} is a file, but there are {len(names)} sequences")
    if args.diagnostics is not None and args.diagnostics.suffix and len(names) > 1:
        raise PolyceptaError(
            f"--diagnostics {args.diagnostics} is a file, but there are {len(names)} sequences: "
            "give a folder (one SEQUENCE.csv per sequence)"
        )
    plans = []
    for name in names:
        render = args.render
        if render is not None and (len(names) > 1 or render.suffix == ""):
            render = render / (f"{name}.mp4" if len(names) > 1 else "")
        diagnostics = args.diagnostics
        if diagnostics is not None and not diagnostics.suffix:
            diagnostics = diagnostics / f"{name}.csv"
        results = args.out if single_file else args.out / f"{name}.txt"
        plans.append(OutputPlan(results, render, diagnostics))
    return plans


def _check_outputs(args: argparse.Namespace) -> None:
    if args.out.suffix == ".txt":
        check_output_file(args.out)
    else:
        check_output_folder(args.out)
    for extra in (args.diagnostics, args.render):
        if extra is not None:
            (check_output_file if extra.suffix else check_output_folder)(extra, "output")
