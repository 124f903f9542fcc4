"""Tracking scores of several cue settings on the full shared sequences, side by side.

    python bench/track_cues.py [--data ../shared/data] [--setting NAME='--cue reid ...' ...]
        [--sequences MOT16-09 PETS09-S2L1 TUD-Campus TUD-Stadtmitte] [--markdown OUT]

Each setting is a list of `polycepta track` options (public detections, every other option at
its default); TrackEval scores every sequence with its own protocol (MOT17 for the MOT16
sequences, MOT15 for the others); the six 30-frame MOT16 cuts are scored combined.
Without --setting: motion only, and the reid cue on the shipped backbone.
"""

from __future__ import annotations

import argparse
import shlex
import tempfile
from pathlib import Path

from paths import data_root
from polycepta.cli import main as cli
from polycepta.eval.metrics import evaluate

REPO = Path(__file__).resolve().parents[1]
# Each entry is one row per setting; a group of sequences is scored combined.
SEQUENCES = {
    "MOT16-09": ["MOT16/train/MOT16-09"],
    "PETS09-S2L1": ["MOT15/train-first500/PETS09-S2L1"],
    "TUD-Campus": ["MOT15/train/TUD-Campus"],
    "TUD-Stadtmitte": ["MOT15/train/TUD-Stadtmitte"],
    "MOT16 30-frame cuts": [
        f"MOT16/train-first30/MOT16-{n}" for n in ("02", "04", "05", "10", "11", "13")
    ],
}
COLUMNS = ("HOTA", "AssA", "IDF1", "IDSW", "MOTA")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=data_root())
    parser.add_argument("--setting", action="append", default=[], metavar="NAME=OPTIONS")
    parser.add_argument("--sequences", nargs="+", default=list(SEQUENCES))
    parser.add_argument("--markdown", type=Path)
    args = parser.parse_args()
    settings = [s.partition("=")[::2] for s in args.setting] or [
        ("motion only", "--cue none"),
        ("reid, shipped backbone", "--cue reid"),
    ]
    lines = ["| sequence | setting | " + " | ".join(COLUMNS) + " |", "|---|---|" + "---|" * 5]
    print("\n".join(lines), flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.sequences:
            seqs = [args.data / rel for rel in SEQUENCES[name]]
            options = {label: lambda i, o=o: shlex.split(o) for label, o in settings}
            outs = track_all(seqs, options, Path(tmp), name)
            result = evaluate(seqs, outs)
            for label in outs:
                lines.append(f"| {name} | {label} | " + " | ".join(cells(result, label)) + " |")
                print(lines[-1], flush=True)
    if args.markdown:
        args.markdown.write_text("\n".join(lines) + "\n")


def track_all(seqs: list[Path], settings: dict, work: Path, name: str) -> dict[str, Path]:
    """`polycepta track` of every sequence (index i) with each setting's options
    ``settings[label](i)``: {label: results folder under ``work``}."""
    outs = {}
    for label, options in settings.items():
        out = work / f"{name}-{len(outs)}".replace(" ", "_")
        for i, seq in enumerate(seqs):
            argv = ["track", str(seq), *options(i), "--out", str(out), "--quiet"]
            if cli(argv) != 0:
                raise SystemExit(f"polycepta {' '.join(argv)} failed")
        outs[label] = out
    return outs


def cells(result, label: str) -> list[str]:
    """The COLUMNS of a result set's combined scores, as table cells."""
    c = result.combined(label)
    return [f"{c[k]:.1f}" if k != "IDSW" else f"{c[k]}" for k in COLUMNS]


if __name__ == "__main__":
    main()
