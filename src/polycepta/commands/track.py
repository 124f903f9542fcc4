"""`polycepta track`: run the tracker over sequences, a dataset or a video."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from polycepta.appearance.reading import DEFAULT_READ, READS
from polycepta.commands.common import (
    add_backbone_args,
    check_output_file,
    check_output_folder,
    cue_argument,
    writing,
)
from polycepta.structures import InputError, PolyceptaError
from polycepta.tracking.config import CUE_SPELLINGS, ReidConfig

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")


def _add_cue_args(p: argparse.ArgumentParser) -> None:
    """The cue to fuse with motion and the reid cue's options."""
    p.add_argument(
        "--cue",
        type=cue_argument,
        default="reid",
        metavar="{" + ",".join(CUE_SPELLINGS) + "}",
        help="appearance cue fused with motion (default reid: the moving average of each "
        "track's embeddings from the shipped person-ReID backbone, the best cue measured on "
        "the training halves; reid-last / reid-ema: the reid cue with that --reid-mode; "
        "polycepta: the appearance state; none: motion only)",
    )
    p.add_argument(
        "--reid-mode",
        choices=("ema", "last"),
        default="ema",
        help="reid cue: moving average of a track's embeddings (default ema), or its last one",
    )
    p.add_argument(
        "--reid-momentum",
        type=float,
        default=ReidConfig.momentum,
        help="reid cue, ema mode: weight of the old feature, f <- m f + (1 - m) new "
        f"(default {ReidConfig.momentum:g}, BoT-SORT's; in [0, 1))",
    )
    p.add_argument("--reid-model", type=Path, help="trained ReID head for --cue reid")
    p.add_argument(
        "--reid-onnx",
        type=Path,
        help="an ONNX person-ReID model for --cue reid instead of the backbone (input "
        "(n, 3, H, W) ImageNet-normalised RGB, size read from the model; batch-1 exports "
        "run one crop per call)",
    )


def add_common_tracking_args(p: argparse.ArgumentParser, cues: bool = True) -> None:
    """Options shared by `track` and `bench` (``cues`` False: without the choice of cue and
    the reid cue's options, for a command that runs only the Polycepta cue)."""
    if cues:
        _add_cue_args(p)
    p.add_argument(
        "--model",
        type=Path,
        help="Polycepta checkpoint (default: the model shipped with the package)",
    )
    p.add_argument(
        "--polycepta-read",
        choices=READS,
        default=DEFAULT_READ,
        help="--cue polycepta with a memory cell: what a track expects after a gap (default "
        f"{DEFAULT_READ}: its appearance memory alone; readout: the memory mixed with the "
        "last estimate by the gap, as fitted for appearance-only association; the memory "
        "tracked better on the training halves)",
    )
    add_backbone_args(p)
    p.add_argument(
        "--tracker-config",
        type=Path,
        help="JSON file of TrackerConfig fields overriding the defaults",
    )
    p.add_argument(
        "--min-score",
        type=float,
        help="drop detections whose raw score is below this, then map the rest by --score-map "
        "(default: keep every row)",
    )
    p.add_argument(
        "--score-map",
        choices=("auto", "identity", "logistic", "constant"),
        default="auto",
        help="map raw detection scores to [0, 1] (default auto: identity when they already "
        "lie in [0, 1]; constant 1 when they only take the values 0 and 1 (flags); else a "
        "logistic, divided by a scale that sends the median to 0.9 when the plain logistic "
        "would saturate, as for ACF margins). The rule used is printed per sequence.",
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
        "crops from them (faster JPEG decoding; default auto: 2 for frames 1000 px tall or "
        "more, where scores measured level with full size, else 1)",
    )


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "track",
        help="track one sequence, every sequence of a dataset, or a video with detections",
        description=(
            "Tracking-by-detection with a Kalman filter and the paper's adaptive gated fusion of "
            "motion (1 - IoU) and appearance. Writes MOTChallenge result files "
            "(frame,id,left,top,width,height,score,-1,-1,-1). SOURCE is a sequence folder, a "
            "dataset root (every folder with a seqinfo.ini below it) or a video file (then "
            "--det or --detector is required)."
        ),
    )
    p.add_argument(
        "source",
        type=Path,
        metavar="SEQ_OR_DATASET",
        help="a MOTChallenge sequence folder (seqinfo.ini, img1/, det/det.txt), a dataset root "
        "(every sequence below it) or a video file (.mp4, .avi, .mov, .mkv, .webm) with --det "
        "or --detector",
    )
    p.add_argument(
        "--det", type=Path, help="detections file (default: each sequence's det/det.txt)"
    )
    p.add_argument(
        "--detector",
        type=Path,
        metavar="FILE.onnx",
        help="for a video without detections: a YOLO-format ONNX detector (YOLOv8-style "
        "(1, 4+nc, N) or YOLOv5-style (1, N, 5+nc) output), run on every frame; persons "
        "(COCO class 0) kept",
    )
    p.add_argument(
        "--detector-min-score",
        type=float,
        default=0.25,
        help="with --detector: drop detections scoring below this (default 0.25)",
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
        help="CSV of every match: motion cost, appearance similarity, fused cost, "
        "mean update gate U (for a dataset: a folder, one SEQUENCE.csv per sequence)",
    )
    add_common_tracking_args(p)
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(run=run)


def tracker_config_from(args: argparse.Namespace):
    """TrackerConfig defaults, overridden by --tracker-config."""
    import dataclasses
    import json

    from polycepta.fields import checked_json_values
    from polycepta.structures import InputError, PolyceptaError
    from polycepta.tracking.config import TrackerConfig, fusion_from_dict

    if args.tracker_config is None:
        return TrackerConfig()
    try:
        values = json.loads(Path(args.tracker_config).read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(
            args.tracker_config, f"not a JSON object of TrackerConfig fields ({exc})"
        ) from None
    if not isinstance(values, dict) or not isinstance(values.get("fusion", {}), dict):
        raise InputError(
            args.tracker_config, "not a JSON object of TrackerConfig fields (fusion: an object)"
        )
    known = {f.name for f in dataclasses.fields(TrackerConfig)}
    unknown = set(values) - known
    if unknown:
        raise InputError(args.tracker_config, f"unknown TrackerConfig fields {sorted(unknown)}")
    try:
        if "fusion" in values:
            values["fusion"] = fusion_from_dict(values["fusion"])
        return TrackerConfig(**checked_json_values(TrackerConfig, values))
    except (TypeError, ValueError, PolyceptaError) as exc:  # unknown fusion field, wrong type
        raise InputError(args.tracker_config, f"bad TrackerConfig value: {exc}") from None


def appearance_options_from(args: argparse.Namespace):
    from polycepta.tracking.build import AppearanceOptions

    return AppearanceOptions(
        cue=args.cue,
        model=args.model,
        reid_mode=args.reid_mode,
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


def _read_det_file(args, info):
    """The --det file, scores mapped by the --min-score / --score-map rule."""
    from polycepta.io.mot import read_detections
    from polycepta.io.scores import apply_score_rule, resolve_score_rule

    det = read_detections(args.det, info)
    rule = resolve_score_rule(score_rule_from(args), det.score)
    return apply_score_rule(det, rule), rule.describe()


def _load_video_sequence(args):
    from polycepta.io.frames import VideoSource
    from polycepta.structures import PolyceptaError, Sequence, SequenceInfo

    if (args.det is None) == (args.detector is None):
        raise PolyceptaError(
            f"{args.source}: a video needs either --det FILE (its detections, MOTChallenge "
            "det.txt rows) or --detector FILE.onnx (a YOLO person detector); there is no "
            "built-in one"
        )
    video = VideoSource(args.source)
    info = SequenceInfo(
        name=args.source.stem,
        frame_rate=video.frame_rate or 30.0,
        length=len(video),
        width=video.width,
        height=video.height,
    )
    if args.detector is not None:
        det, rule = _detect(args, video), f"detector confidences >= {args.detector_min_score}"
    else:
        det, rule = _read_det_file(args, info)
    return Sequence(info=info, root=args.source.parent, det=det, score_rule=rule), video


def _detect(args, video):
    """Detections of every frame of ``video`` by the --detector model (a first pass)."""
    from polycepta.detection.yolo_onnx import YoloConfig, YoloOnnxDetector, detect_frames

    detector = YoloOnnxDetector(args.detector, YoloConfig(min_score=args.detector_min_score))
    print(f"{args.source.name}: detecting with {args.detector.name}")
    return detect_frames(video, detector)


def run(args: argparse.Namespace) -> int:
    from polycepta.io.mot import write_results
    from polycepta.tracking.build import TrackerFactory
    from polycepta.tracking.sequence import MatchDiagnostics, track_sequence, write_diagnostics_csv

    config = tracker_config_from(args)
    options = appearance_options_from(args)
    _check_outputs(args)
    factory = TrackerFactory(config, options)  # loads the backbone and the model once
    jobs = _load_jobs(args, options)
    single_file = args.out.suffix == ".txt"
    if single_file and len(jobs) > 1:
        raise PolyceptaError(f"--out {args.out} is a file, but there are {len(jobs)} sequences")
    if args.diagnostics is not None and args.diagnostics.suffix and len(jobs) > 1:
        raise PolyceptaError(
            f"--diagnostics {args.diagnostics} is a file, but there are {len(jobs)} sequences: "
            "give a folder (one SEQUENCE.csv per sequence)"
        )
    for seq, frame_source in jobs:
        diagnostics = MatchDiagnostics() if args.diagnostics else None
        tracker = factory.tracker(seq.info.frame_rate)
        results = track_sequence(
            seq,
            tracker,
            progress=not args.quiet,
            diagnostics=diagnostics,
            frame_source=frame_source,
            decode_reduce=None if args.decode_reduce == "auto" else int(args.decode_reduce),
        )
        # Named after the folder, as TrackEval (and `polycepta eval`) look results up.
        name = seq.root.name if frame_source is None else seq.info.name
        out = args.out if single_file else args.out / f"{name}.txt"
        with writing(out):
            out.parent.mkdir(parents=True, exist_ok=True)
            write_results(out, results)
        print(
            f"{seq.info.name}: {len(results)} boxes, {len(set(results.track_id.tolist()))} "
            f"tracks -> {out}"
        )
        if options.cue != "none":
            print(f"  {fusion_line(tracker)}")
        if args.render is not None:
            _render(args, seq, frame_source, results, name, len(jobs))
        if diagnostics is not None:
            path = args.diagnostics
            path = path if path.suffix else path / f"{name}.csv"
            with writing(path):
                path.parent.mkdir(parents=True, exist_ok=True)
                write_diagnostics_csv(path, diagnostics)
            print(f"  diagnostics: {len(diagnostics)} matches -> {path}")
    return 0


def fusion_line(tracker) -> str:
    """The fusion weight the tracker uses at its frame rate, and where it comes from
    (``FusionConfig.alpha`` is the weight at low frame rates; see ``alpha_high``)."""
    used, given = tracker.fusion, tracker.config.fusion
    low, high = given.frame_rates
    source = (
        f"alpha {given.alpha:g} up to {low:g} fps, alpha_high {given.alpha_high:g} from "
        f"{high:g} fps, log-linear between"
        if given.alpha_high is not None
        else "alpha at every frame rate"
    )
    return f"fusion: alpha {used.alpha:.4f} at {tracker.frame_rate:g} fps ({source})"


def _check_outputs(args: argparse.Namespace) -> None:
    if args.out.suffix == ".txt":
        check_output_file(args.out)
    else:
        check_output_folder(args.out)
    for extra in (args.diagnostics, args.render):
        if extra is not None:
            (check_output_file if extra.suffix else check_output_folder)(extra, "output")


def _load_jobs(args: argparse.Namespace, options) -> list[tuple]:
    """(sequence, frame source or None) per sequence to track, detections loaded."""
    from polycepta.io.frames import check_images
    from polycepta.io.mot import find_sequences, load_sequence

    if args.source.is_file() and args.source.suffix.lower() in VIDEO_SUFFIXES:
        return [_load_video_sequence(args)]
    if args.detector is not None:
        raise PolyceptaError("--detector is for a video file; sequences bring det/det.txt")
    folders = find_sequences(args.source)
    if args.det is not None and len(folders) > 1:
        raise PolyceptaError("--det names one detections file: give one sequence, not a dataset")
    jobs = []
    rule = score_rule_from(args)
    for folder in folders:
        seq = load_sequence(folder, with_gt=False, with_det=args.det is None, score_rule=rule)
        if args.det is not None:
            seq.det, seq.score_rule = _read_det_file(args, seq.info)
        print(f"{seq.info.name}: detection scores: {seq.score_rule}")
        if options.cue != "none" and seq.info.image_dir is None:
            raise InputError(
                folder, "no image folder: the appearance cue needs frames (or use --cue none)"
            )
        if seq.info.image_dir is not None and args.render:
            # Rendering reads the frames itself (tracking checks them in track_sequence).
            check_images(seq.info, allow_extra=True)
        if len(seq.det) == 0:
            print(f"warning: {seq.info.name}: the detections file has no rows", file=sys.stderr)
        jobs.append((seq, None))
    return jobs


def _render(args, seq, frame_source, results, name: str, n_jobs: int) -> None:
    from polycepta.render.config import RenderConfig
    from polycepta.render.render import render_sequence

    target = args.render
    if n_jobs > 1 or target.suffix == "":
        target = args.render / (f"{name}.mp4" if n_jobs > 1 else "")
    source = frame_source if frame_source is not None else seq.info
    if frame_source is None and seq.info.image_dir is None:
        raise InputError(seq.root, "no image folder (imDir of seqinfo.ini) to render")
    with writing(target):
        render_sequence(
            results,
            source,
            target,
            RenderConfig(),
            progress=not args.quiet,
            label=f"polycepta ({args.cue})",
        )
    print(f"  rendered -> {target}")
