"""Appearance study of backbones on the held-out halves of MOT sequences (no training).

    python bench/reid_backbones.py SEQ_OR_ROOT... [--weights NAME=FILE ...] [--reid-onnx FILE]
        [--gaps 1 15 30] [--json OUT]

For each backbone (default: the shipped one; ``--weights`` adds backbone files or ImageNet
weights, ``--reid-onnx`` ONNX ReID models) prints, at every gap k, mean similarity / margin /
appearance-only switches of the frame-t embedding ("raw") and of its moving average ("EMA",
momentum 0.9), over the ground-truth objects of every sequence's second half (the half no
model was trained or tuned on; paper: Qualitative Appearance-State Evolution).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from polycepta.data.quality import ema_estimates, quality_report, raw_estimates
from polycepta.embedding.embedder import make_embedder
from polycepta.embedding.onnx_reid import OnnxReidEmbedder
from polycepta.train.dataset import DataConfig, load_training_data


def embedders(args) -> dict:
    out = {"shipped backbone": make_embedder("auto", threads=2)} if not args.no_shipped else {}
    for item in args.weights:
        name, _, path = item.rpartition("=")
        out[name or Path(path).name] = make_embedder("auto", Path(path), threads=2)
    for path in args.reid_onnx:
        out[path.name] = OnnxReidEmbedder(path, threads=2)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sequences", nargs="+", type=Path)
    parser.add_argument("--weights", action="append", default=[], metavar="NAME=FILE")
    parser.add_argument("--reid-onnx", action="append", default=[], type=Path)
    parser.add_argument("--no-shipped", action="store_true")
    parser.add_argument("--gaps", type=int, nargs="+", default=[1, 15, 30])
    parser.add_argument("--cache-dir", type=Path)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    gaps = tuple(args.gaps)
    results = {}
    print("similarity / margin / switches on the held-out halves of:", *map(str, args.sequences))
    for name, embedder in embedders(args).items():
        data = load_training_data(
            args.sequences, embedder, DataConfig(split="half", cache_dir=args.cache_dir), False
        )
        objects = data.validation
        for kind, estimates in (("raw", raw_estimates(objects)), ("EMA", ema_estimates(objects))):
            report = quality_report(objects, estimates, gaps)
            results[f"{name}, {kind}"] = report
            cells = "   ".join(
                f"k={g}: {report[f'gap{g}']['similarity']:.4f} / "
                f"{report[f'gap{g}']['margin']:.4f} / {report[f'gap{g}']['switches']}"
                for g in gaps
            )
            print(f"{name + ', ' + kind:44s} {cells}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
