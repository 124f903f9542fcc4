"""`polycepta study`: the appearance-quality study (paper, Table I, its figure and the
learning ablations) on the held-out halves of sequences."""

from __future__ import annotations

import argparse
from pathlib import Path

from polycepta.commands.common import add_embedding_args, add_pool_args, pool_from

ROWS_HELP = (
    "comma-separated rows or groups: raw, ema, reid, plain, vrr, gate, full, no_orth, "
    "no_erasure; groups ablations (plain,vrr,gate,full), learning (full,no_orth,no_erasure), "
    "all (default raw,ema,reid,ablations,learning)"
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "study",
        help="appearance-quality study: Table I, lifetime figure, learning ablations",
        description=(
            "Train every method on the first halves of the sequences' ground-truth tracks "
            "(same objects, epochs and seed for all) and compare, on the second halves, how "
            "close each method's estimate at frame t is to the true appearance at t + k: P50 "
            "and P10 of the cosine at the start and the end of the objects' lives, the margin "
            "D1 - D2 and appearance-only identity switches. Writes study.md, study.json, "
            "study.csv, study_lifetime_gap1.png, study_switches.png and the trained "
            "checkpoints (models/) into --out."
        ),
    )
    p.add_argument("data", nargs="+", type=Path, metavar="DATA", help="sequence folders or roots")
    p.add_argument(
        "--out", type=Path, default=Path("study"), help="output folder (default: ./study)"
    )
    p.add_argument(
        "--gaps", type=int, nargs="+", default=[1, 15, 30], help="frame gaps k (default 1 15 30)"
    )
    from polycepta.train.config import TrainConfig  # no torch: the parser stays light

    train = TrainConfig()
    p.add_argument(
        "--epochs",
        type=int,
        default=train.epochs,
        help=f"epochs of every trained row (default {train.epochs}, TrainConfig's)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=train.seed,
        help=f"seed of every trained row (default {train.seed}, TrainConfig's)",
    )
    p.add_argument("--rows", default="raw,ema,reid,ablations,learning", help=ROWS_HELP)
    p.add_argument(
        "--select",
        choices=("best", "last"),
        default="best",
        help="evaluate the best epoch on the held-out halves (as polycepta train keeps it; "
        "default) or the last epoch (no selection on the evaluated objects)",
    )
    p.add_argument(
        "--model",
        type=Path,
        metavar="FILE",
        help="evaluate this Polycepta checkpoint as the full row instead of training it",
    )
    p.add_argument(
        "--reid",
        type=Path,
        metavar="FILE",
        help="evaluate this ReID checkpoint as the ReID row instead of training it",
    )
    p.add_argument(
        "--cross-category",
        type=int,
        nargs=2,
        metavar=("A", "B"),
        help="also train on MOTChallenge class A and test on classes A and B (e.g. 1 3: "
        "pedestrians -> cars); refused with the per-class counts when the data is too thin",
    )
    p.add_argument(
        "--start-lifetime",
        type=int,
        default=10,
        help="start window: lifetime < this many frames (10)",
    )
    p.add_argument(
        "--end-lifetime",
        type=int,
        default=100,
        help="end window: lifetime >= this many frames (100)",
    )
    p.add_argument(
        "--all-objects",
        action="store_true",
        help="P50/P10 windows over all objects, not only those living >= --end-lifetime frames",
    )
    add_embedding_args(p)
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads for training (1: the cell's ops are too small to share)",
    )
    add_pool_args(p, "row (trained and evaluated)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import time

    from polycepta.commands.common import check_output_folder
    from polycepta.embedding.crops import CropConfig
    from polycepta.embedding.embedder import make_embedder
    from polycepta.structures import PolyceptaError
    from polycepta.study.cross import CrossCategoryConfig
    from polycepta.study.metrics import Windows
    from polycepta.study.report import format_table
    from polycepta.study.run import StudyRequest, run_study_request
    from polycepta.study.table import StudyConfig
    from polycepta.train.loop import TrainConfig

    check_output_folder(args.out)
    pool = pool_from(args)
    try:
        windows = Windows(args.start_lifetime, args.end_lifetime, not args.all_objects)
    except ValueError as exc:
        raise PolyceptaError(f"--start-lifetime/--end-lifetime: {exc}") from None
    study = StudyConfig(
        gaps=tuple(args.gaps),
        windows=windows,
        rows=tuple(args.rows.split(",")),
        train=TrainConfig(epochs=args.epochs, seed=args.seed),
        select=args.select,
    )
    cross = CrossCategoryConfig(*args.cross_category) if args.cross_category else None
    request = StudyRequest(
        data=tuple(args.data),
        out=args.out,
        study=study,
        cross=cross,
        model=args.model,
        reid=args.reid,
        cache_dir=args.cache_dir,
        progress=not args.quiet,
        threads=args.threads,
        pool=pool,
    )
    started = time.perf_counter()
    embedder = make_embedder(
        args.backend, args.weights, (CropConfig(*args.crop) if args.crop else None), threads=2
    )
    outcome = run_study_request(request, embedder, log=print)
    print()
    print(format_table(outcome.result))
    print(f"\nstudy took {time.perf_counter() - started:.0f} s; wrote:")
    for path in outcome.files:
        print(f"  {path}")
    return 0
