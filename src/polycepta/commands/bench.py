"""`polycepta bench`: the paper's efficiency table, measured on a real sequence."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from polycepta.commands.track_args import (
    add_common_tracking_args,
    score_rule_from,
    tracker_config_from,
)

DEFAULT_WARMUP_FRAMES = 10  # as ThroughputConfig.warmup_frames (not imported: keeps --help light)
DEFAULT_THREADS = 2  # the tracking issue's target machine has 2 cores
ENV_DATA = "POLYCEPTA_DATA"  # the data root; the package knows no data path of its own
DEFAULT_SEQUENCE = "MOT16/train/MOT16-09"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench",
        help="measure throughput of every pipeline stage (the paper's efficiency table)",
        description=(
            "Time image decoding, feature extraction (torch eager, torch channels_last, "
            "onnxruntime), Polycepta state evolution (eager, TorchScript), association (with "
            "embeddings precomputed, and motion only) and the full system (decode to "
            "assignment) over the same frames of one sequence, each stage on its own, and "
            "print them beside the paper's figures. The first --warmup frames are not timed. "
            "--backend auto measures both runtimes; torch or onnx only that one."
        ),
    )
    p.add_argument(
        "sequence",
        nargs="?",
        type=Path,
        metavar="SEQ",
        help="MOTChallenge sequence folder with img1/ and det/det.txt (default: "
        f"{DEFAULT_SEQUENCE} under ${ENV_DATA})",
    )
    p.add_argument(
        "--frames", type=int, help="process only frames 1..N (default: all), warm-up included"
    )
    p.add_argument(
        "--warmup",
        type=int,
        default=DEFAULT_WARMUP_FRAMES,
        help=f"untimed frames at the start of each stage (default {DEFAULT_WARMUP_FRAMES})",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=DEFAULT_THREADS,
        help=f"torch / onnxruntime / OpenCV threads (default {DEFAULT_THREADS})",
    )
    p.add_argument("--json", type=Path, help="also write the report as JSON")
    p.add_argument("--markdown", type=Path, help="also write the table as markdown")
    p.add_argument(
        "--random-backbone",
        action="store_true",
        help="random backbone weights instead of a file (same cost; for a try without weights)",
    )
    add_common_tracking_args(p, cues=False)
    p.set_defaults(run=run)  # the pipeline bench measures is Polycepta's: no --cue


def run(args: argparse.Namespace) -> int:
    from polycepta.io.mot import load_sequence
    from polycepta.profiling.measure import ThroughputConfig, measure_throughput
    from polycepta.profiling.report import format_table, write_json, write_markdown

    folder = args.sequence or _default_sequence()
    config = ThroughputConfig(
        max_frames=args.frames,
        warmup_frames=args.warmup,
        threads=args.threads,
        backend=args.backend,
        weights=args.weights,
        random_backbone=args.random_backbone,
        model=args.model,
        tracker=tracker_config_from(args),
        decode_reduce=None if args.decode_reduce == "auto" else int(args.decode_reduce),
        polycepta_read=args.polycepta_read,
    )
    sequence = load_sequence(folder, with_gt=False, score_rule=score_rule_from(args))
    report = measure_throughput(sequence, config)
    print(format_table(report))
    if args.json is not None:
        print(f"JSON -> {write_json(report, args.json)}")
    if args.markdown is not None:
        print(f"markdown -> {write_markdown(report, args.markdown)}")
    return 0


def _default_sequence() -> Path:
    from polycepta.structures import PolyceptaError

    root = os.environ.get(ENV_DATA)
    folder = Path(root) / DEFAULT_SEQUENCE if root else None
    if folder is None or not (folder / "seqinfo.ini").is_file():
        raise PolyceptaError(
            f"no SEQ given and no {DEFAULT_SEQUENCE} under ${ENV_DATA} ({root or 'not set'}): "
            "pass a sequence folder or set the data root"
        )
    return folder
