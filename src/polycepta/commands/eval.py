"""`polycepta eval`: score tracker results against ground truth with TrackEval."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

# Spelled out here so that building the parser does not import TrackEval (half a second);
# polycepta.eval.metrics checks the same names (tests keep the two equal).
BENCHMARK_CHOICES = ("auto", "MOT15", "MOT16", "MOT17", "MOT20", "KITTI")
METRIC_CHOICES = ("HOTA", "CLEAR", "Identity")
KITTI_CLASS_CHOICES = ("car", "pedestrian")


@dataclass(frozen=True)
class EvalCommand:
    """What `polycepta eval` was asked to do."""

    gt: Path  # a sequence folder, a dataset root, or (KITTI) label file(s)
    results: tuple[Path, ...]  # folders of <SEQ>.txt, or single .txt files
    benchmark: str = "auto"  # protocol per sequence from its gt columns
    metrics: tuple[str, ...] = METRIC_CHOICES
    kitti_class: str = "car"  # KITTI's headline class
    seqmap: Path | None = None  # KITTI: score only the sequences of this seqmap
    allow_missing: bool = False  # a missing result file is an error, not an empty result
    csv: Path | None = None
    json: Path | None = None


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "eval",
        help="score tracker results with TrackEval (HOTA, MOTA, IDF1, ...)",
        description=(
            "Score tracker results against ground truth with TrackEval (MotChallenge2DBox, "
            "pedestrian class; or Kitti2DBox) and print one row per result set and sequence, "
            "plus a COMBINED row over all sequences. Ratios are percentages. Every file is "
            "checked first: a malformed line is reported as FILE:LINE."
        ),
    )
    p.add_argument(
        "gt",
        metavar="GT_DATASET_OR_SEQ",
        type=Path,
        help=(
            "ground truth: a MOTChallenge sequence folder (gt/gt.txt + seqinfo.ini, whose "
            "seqLength is the number of frames scored) or a dataset root, of which every "
            "sequence with gt/gt.txt is scored. KITTI: a label_02/<SEQ>.txt file, a label_02 "
            "folder or the folder holding label_02"
        ),
    )
    p.add_argument(
        "results",
        metavar="RESULTS",
        nargs="+",
        type=Path,
        help=(
            "one or more result sets: a folder holding <SEQ>.txt for every sequence "
            "(MOTChallenge: frame,id,left,top,width,height,score[,...]), or a single .txt file "
            "when GT is one sequence. Each set is named after its folder (a file: its name "
            "without .txt); equal names get their parent folders prefixed"
        ),
    )
    p.add_argument(
        "--benchmark",
        choices=BENCHMARK_CHOICES,
        default="auto",
        help=(
            "evaluation protocol. auto (default): per sequence from its gt columns, 9 -> MOT17 "
            "(pedestrians with consider=1; boxes on distractor classes ignored), 10 -> MOT15 "
            "(consider=0 rows not scored, boxes on them are false positives). MOT16 scores as "
            "MOT17 does. KITTI: KITTI tracking label files, see --kitti-class"
        ),
    )
    p.add_argument(
        "--metrics",
        nargs="+",
        choices=METRIC_CHOICES,
        default=list(METRIC_CHOICES),
        metavar="METRIC",
        help="TrackEval metric families to run: HOTA, CLEAR (MOTA, IDSW, ...), Identity (IDF1, "
        "...); default all. Put this option after the positional arguments",
    )
    p.add_argument(
        "--kitti-class",
        choices=KITTI_CLASS_CHOICES,
        default="car",
        help="class scored with --benchmark KITTI (default: car)",
    )
    p.add_argument(
        "--seqmap",
        type=Path,
        metavar="FILE",
        help="KITTI: score only the sequences listed in this TrackEval seqmap (e.g. "
        "evaluate_tracking.seqmap.val); default every label file",
    )
    p.add_argument(
        "--allow-missing",
        action="store_true",
        help="score a sequence without a result file as an empty result (default: error)",
    )
    p.add_argument("--csv", type=Path, metavar="FILE", help="also write every metric as CSV")
    p.add_argument("--json", type=Path, metavar="FILE", help="also write every metric as JSON")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    command = EvalCommand(
        gt=args.gt,
        results=tuple(args.results),
        benchmark=args.benchmark,
        metrics=tuple(args.metrics),
        kitti_class=args.kitti_class,
        seqmap=args.seqmap,
        allow_missing=args.allow_missing,
        csv=args.csv,
        json=args.json,
    )
    return execute(command)


def execute(command: EvalCommand) -> int:
    from polycepta.eval.metrics import KITTI, evaluate, find_gt_sequences, name_result_sets
    from polycepta.eval.report import format_table, write_csv, write_json
    from polycepta.structures import PolyceptaError

    is_kitti = command.benchmark == KITTI
    if command.seqmap is not None and not is_kitti:
        raise PolyceptaError("--seqmap selects KITTI sequences: use it with --benchmark KITTI")
    result = evaluate(
        find_gt_sequences(command.gt, kitti=is_kitti, seqmap=command.seqmap),
        name_result_sets(command.results),
        benchmark=command.benchmark,
        kitti=is_kitti,
        metrics=command.metrics,
        allow_missing=command.allow_missing,
        kitti_class=command.kitti_class,
    )
    print(format_table(result))
    for path, write in ((command.csv, write_csv), (command.json, write_json)):
        if path is not None:
            try:
                write(result, path)
            except OSError as exc:
                raise PolyceptaError(f"cannot write {path}: {exc.strerror or exc}") from None
            print(f"wrote {path}")
    return 0
