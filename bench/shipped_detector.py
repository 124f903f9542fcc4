"""Tracking from the shipped person detector's own detections against the public ones.

    python bench/shipped_detector.py [--data ../shared/data] [--min-scores 0.1] [--strips auto]
        [--sequences MOT16-09 PETS09-S2L1] [--out DIR] [--markdown OUT]

The detector runs once over each sequence's image folder (its frames/s measured, 2 threads),
keeping every person scoring >= 0.05 in SEQ.det.txt; `polycepta track` (defaults, cue reid)
then tracks those with each `--min-score` cut, and the public det/det.txt, and TrackEval
scores them (MOT17 protocol for MOT16, MOT15 for PETS09). Choose the cut on the MOT16 30-frame
cuts (`--sequences "MOT16 30-frame cuts"`), report it on MOT16-09 and PETS09-S2L1.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from paths import data_root
from polycepta.detection.load import load_detector, shipped_detector_path
from polycepta.detection.ssd_onnx import SSD_MIN_SCORE
from polycepta.detection.yolo_onnx import detect_frames
from polycepta.eval.metrics import evaluate
from polycepta.io.frames import ImageFolderSource
from polycepta.io.mot import write_detections
from polycepta.io.seqinfo import read_seqinfo
from track_cues import COLUMNS, SEQUENCES, cells, track_all

KEEP = 0.05  # every detection kept in the file; the tracking cut is --min-score


def detect(seq: Path, out: Path, detector) -> tuple[Path, float, int]:
    """(det file of ``seq`` by ``detector``, frames/s, frames)."""
    frames = ImageFolderSource(read_seqinfo(seq / "seqinfo.ini"))
    start = time.perf_counter()
    det = detect_frames(frames, detector)
    seconds = time.perf_counter() - start
    path = out / f"{seq.name}.det.txt"
    write_detections(path, det)
    return path, len(frames) / seconds, len(frames)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=data_root())
    parser.add_argument("--sequences", nargs="+", default=["MOT16-09", "PETS09-S2L1"])
    parser.add_argument("--min-scores", nargs="+", type=float, default=[SSD_MIN_SCORE])
    parser.add_argument("--strips", default="auto", help="the detector's strips per frame")
    parser.add_argument("--out", type=Path, help="keep the det files here (default: a temp dir)")
    parser.add_argument("--markdown", type=Path)
    args = parser.parse_args()
    detector = load_detector(shipped_detector_path(), KEEP, threads=2, strips=args.strips)
    lines = ["| sequence | detections | " + " | ".join(COLUMNS) + " | detector frames/s |",
             "|---|---|" + "---|" * 6]  # fmt: skip
    print("\n".join(lines), flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        work = args.out or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        for name in args.sequences:
            seqs = [args.data / rel for rel in SEQUENCES[name]]
            dets = [detect(seq, work, detector) for seq in seqs]
            fps = sum(n for *_, n in dets) / sum(n / f for _, f, n in dets)
            settings = {"public det.txt": lambda i: []}
            for cut in args.min_scores:
                settings[f"shipped detector >= {cut:g}"] = lambda i, cut=cut, dets=dets: [
                    "--det", str(dets[i][0]), "--min-score", str(cut)
                ]  # fmt: skip
            outs = track_all(seqs, settings, work, name)
            result = evaluate(seqs, outs)
            for label in outs:
                speed = f"{fps:.1f}" if label != "public det.txt" else ""
                row = " | ".join(cells(result, label))
                lines.append(f"| {name} | {label} | {row} | {speed} |")
                print(lines[-1], flush=True)
    if args.markdown:
        args.markdown.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
