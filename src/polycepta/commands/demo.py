"""`polycepta demo`: the whole pipeline on built-in data, end to end."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="self-contained end-to-end run: synthetic data, training, tracking, evaluation",
        description=(
            "Makes a synthetic training sequence and a test sequence (people in different "
            "clothes crossing each other at 10 fps, half of the pairs turning back, and two "
            "walking one in front of the other), trains a Polycepta model on the first, tracks "
            "the second with every appearance cue (none, reid-last, reid-ema, reid-ema-0.95, "
            "reid-adaptive, polycepta, context-gate), scores them with TrackEval, names the "
            "cues that tracked alike, and writes metrics.csv, metrics.png and tracks.gif. With "
            "--data SEQ it trains on the first half of a real sequence and tracks the second. "
            "Nothing is downloaded: the person-ReID backbone ships with the package."
        ),
    )
    p.add_argument("--data", type=Path, help="a real MOTChallenge sequence folder instead")
    p.add_argument(
        "--out", type=Path, default=Path("polycepta-demo"), help="output folder (./polycepta-demo)"
    )
    p.add_argument(
        "--weights", type=Path, help="backbone file (default: the shipped person-ReID backbone)"
    )
    p.add_argument("--epochs", type=int, default=5, help="Polycepta training epochs (default 5)")
    p.add_argument("--seed", type=int, default=0, help="seed of the data and training (0)")
    p.add_argument("--no-render", action="store_true", help="skip the GIF")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from polycepta.demo import DemoConfig, run_demo

    run_demo(
        DemoConfig(
            out=args.out,
            data=args.data,
            weights=args.weights,
            epochs=args.epochs,
            seed=args.seed,
            render=not args.no_render,
            progress=not args.quiet,
        )
    )
    return 0
