"""`polycepta track`: run the tracker over sequences, a dataset or a video.

Everything the user gave is checked (output paths, --tracker-config, model files, the inputs
and their detections) before the backbone or any model is loaded; then each input is tracked
by :func:`polycepta.commands.track_one.track_input`, here or on Ray workers
(:mod:`polycepta.commands.track_many`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from polycepta.commands.common import (
    add_pool_args,
    check_output_file,
    check_output_folder,
    pool_from,
)
from polycepta.commands.track_args import (
    add_common_tracking_args,
    appearance_options_from,
    check_model_files,
    score_rule_from,
    tracker_config_from,
)
from polycepta.devices import add_device_arg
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
            "a seqinfo.ini below it) or a video file (its people found by the person detector "
            "shipped with the package unless --det or --detector is given); give several, or a "
            "--manifest, and --workers N tracks them in parallel on Ray."
        ),
    )
    p.add_argument(
        "source",
        type=Path,
        nargs="*",
        metavar="SEQ_OR_DATASET",
        help="MOTChallenge sequence folders (seqinfo.ini, img1/, det/det.txt), dataset roots "
        "(every sequence below them) or video files (.mp4, .avi, .mov, .mkv, ... or any "
        "format OpenCV reads); one or more, or none with --manifest",
    )
    p.add_argument(
        "--manifest",
        type=Path,
        metavar="FILE",
        help="a text file of inputs, one per line: SOURCE [DET [NAME]] (a video or sequence "
        "folder, its detections file or - for its own, the results' file stem; paths relative "
        "to the file, # comments)",
    )
    p.add_argument(
        "--det",
        type=Path,
        help="detections file in MOTChallenge det.txt rows (default: each sequence's "
        "det/det.txt; for a video: the shipped person detector's, see --detector)",
    )
    p.add_argument(
        "--detector",
        type=Path,
        metavar="FILE.onnx",
        help="for a video without --det: an ONNX detector run on every frame, persons (COCO "
        "class 0) kept: YOLOv8/v11 (1, 4+nc, N), YOLOv5/v7 (1, N, 5+nc), YOLOX (1, N, 5+nc), "
        "grid-decoded or not, or a TF Object Detection API SSD (default: the shipped one, "
        "SSDLite-MobileNetV2 COCO, see src/polycepta/models/PERSON_DETECTOR.md)",
    )
    p.add_argument(
        "--detector-min-score",
        type=float,
        help="for a video: drop detections the detector scores below this (default: 0.1 for "
        "the shipped detector, chosen on the MOT16 30-frame cuts; 0.25 for a YOLO export)",
    )
    p.add_argument(
        "--detector-strips",
        choices=("auto", "1", "2", "3", "4"),
        default="auto",
        help="the shipped detector (an SSD) sees 300 x 300 pixels: cut each frame into this "
        "many overlapping vertical strips, detected one by one (default auto: each strip at "
        "most 0.75 times as wide as tall, 3 for 16:9 frames, 2 for 4:3; 1 is fastest)",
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
    add_device_arg(
        p,
        "where the backbone runs (torch, or onnxruntime with its CUDA provider); the tracker "
        "stays on the CPU",
    )
    _add_run_args(p)
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(run=run)


def _add_run_args(p: argparse.ArgumentParser) -> None:
    """Many inputs: workers, a Ray cluster, resuming."""
    add_pool_args(p, "input (video or sequence)")
    p.add_argument(
        "--skip-existing",
        action="store_true",
        help="skip inputs already finished in --out with the same settings, detections and "
        "result file (recorded in OUT/polycepta-finished.jsonl after each input); a changed "
        "setting re-tracks",
    )


def run(args: argparse.Namespace) -> int:
    from polycepta.commands.track_one import RunOptions

    # Cheap checks first: torch and the models load only once every input is known good.
    config = tracker_config_from(args)
    check_model_files(args)
    _check_outputs(args)
    pool = pool_from(args)
    inputs = _load_inputs(args, parse_cue(args.cue)[0])
    plans = _output_plans(args, [item.name for item in inputs])
    options = appearance_options_from(args)
    one_here = len(inputs) == 1 and not pool.uses_ray
    run_options = RunOptions(
        progress=not args.quiet and one_here,  # else one bar over all inputs
        decode_reduce=None if args.decode_reduce == "auto" else int(args.decode_reduce),
        label=f"polycepta ({args.cue})",
    )
    return _track(args, inputs, plans, config, options, run_options, pool)


def _track(args, inputs, plans, config, options, run_options, pool) -> int:
    import dataclasses
    import time

    from polycepta.commands.track_many import (
        settings_digest,
        summary_line,
        tasks_of,
        track_many,
        worker_factory,
    )
    from polycepta.devices import resolve_device

    if pool.address is None:
        resolve_device(args.device)  # a missing GPU: one line, before any model loads
    options = dataclasses.replace(options, device=args.device)
    if pool.uses_ray:
        options = dataclasses.replace(options, threads=_worker_threads(pool))
        pool = dataclasses.replace(pool, cpus_per_worker=options.threads)
    tasks = tasks_of(inputs, plans)
    many = len(tasks) > 1 or pool.uses_ray  # one bar over all inputs, and a summary
    started = time.perf_counter()
    outcomes = track_many(
        tasks,
        worker_factory(config, options, run_options, live=not pool.uses_ray),
        pool,
        settings_digest(config, options, run_options),
        skip_existing=args.skip_existing,
        progress=not args.quiet and many,
    )
    if many:
        print(summary_line(outcomes, time.perf_counter() - started))
    return 0


def _worker_threads(pool) -> int:
    """Threads (and CPUs reserved) per worker: this machine's cores shared out, or 1 on a
    cluster (whose machines are not this one: start a worker per CPU). Results do not
    depend on it (embeddings are bit-identical on 1 and 2 threads)."""
    import os

    if pool.address is not None:
        return 1
    return max(1, (os.cpu_count() or 1) // pool.workers)


def _load_inputs(args: argparse.Namespace, cue: str) -> list:
    """The inputs of every SEQ_OR_DATASET and --manifest line, their names unique."""
    import dataclasses

    from polycepta.commands.track_inputs import InputOptions, load_inputs

    if not args.source and args.manifest is None:
        raise PolyceptaError("name what to track: SEQ_OR_DATASET ... or --manifest FILE")
    if args.det is not None and len(args.source) + (args.manifest is not None) > 1:
        raise PolyceptaError(
            "--det names one detections file: give one input (a manifest gives each line its "
            "own DET)"
        )
    options = InputOptions(
        det=args.det,
        detector=args.detector,
        detector_min_score=args.detector_min_score,
        detector_strips=args.detector_strips,
        score_rule=score_rule_from(args),
        needs_frames=cue != "none",
        render=args.render is not None,
    )
    inputs = [item for source in args.source for item in load_inputs(source, options)]
    if args.manifest is not None:
        from polycepta.runs.manifest import read_manifest

        for entry in read_manifest(args.manifest):
            entry_options = dataclasses.replace(options, det=entry.det)
            for item in _manifest_inputs(args.manifest, entry, entry_options, load_inputs):
                inputs.append(item)
    _check_unique_names(inputs)
    return inputs


def _manifest_inputs(manifest: Path, entry, options, load_inputs) -> list:
    """A manifest line's input, named as the line says; errors without a file of their own
    name the line."""
    from polycepta.structures import InputError

    try:
        items = load_inputs(entry.source, options)
    except InputError:
        raise
    except PolyceptaError as exc:
        raise InputError(manifest, str(exc), entry.line) from None
    for item in items:
        item.name = entry.name or item.name
    return items


def _check_unique_names(inputs: list) -> None:
    seen: dict[str, object] = {}
    for item in inputs:
        where = item.video.path if item.video is not None else item.sequence.root
        if item.name in seen:
            raise PolyceptaError(
                f"two inputs would both write {item.name}.txt ({seen[item.name]} and {where}): "
                "name them in a --manifest (SOURCE DET NAME)"
            )
        seen[item.name] = where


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
