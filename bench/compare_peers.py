"""Our defaults on the sequences of ``shared/benchmarks/peers.md``, beside the best peers.

    python bench/compare_peers.py [--data DIR] [--weights FILE] [--cues reid polycepta none]

Runs `polycepta track` with its defaults (public detections, the shipped person-ReID backbone
and model; each cue of ``--cues``, the default cue ``reid`` first) on each sequence of the
peers table, scores it with TrackEval exactly as the peers were scored
(MotChallenge2DBox, pedestrian class; MOT17 protocol for MOT16-09, MOT15 for PETS09-S2L1), and
prints our rows beside the peer with the best HOTA, the best IDF1 and the fewest ID switches.
"""

from __future__ import annotations

import argparse
import re
import tempfile
from pathlib import Path

from paths import data_root, shared_root
from polycepta.cli import main as cli
from polycepta.eval.metrics import evaluate

REPO = Path(__file__).resolve().parents[1]
SEQUENCES = {
    "MOT16-09": "MOT16/train/MOT16-09",
    "PETS09-S2L1": "MOT15/train-first500/PETS09-S2L1",
}
COLUMNS = ("HOTA", "DetA", "AssA", "MOTA", "IDF1", "IDSW", "FP", "FN")


def peer_rows(peers_md: Path) -> dict[str, list[dict]]:
    """The main table of each sequence section of peers.md: {sequence: [row, ...]}."""
    rows: dict[str, list[dict]] = {}
    section = None
    for line in peers_md.read_text().splitlines():
        if line.startswith("## "):
            section = line[3:].strip()
            header = None
        elif section in SEQUENCES and line.startswith("| tracker | HOTA"):
            header = [c.strip() for c in line.strip("|").split("|")]
        elif section in SEQUENCES and line.startswith("| ") and header and "---" not in line:
            cells = [c.strip() for c in line.strip("|").split("|")]
            if len(cells) == len(header):
                row = {"tracker": cells[0]}
                for k, v in zip(header[1:], cells[1:], strict=True):
                    row[k] = float(re.sub(r"[^0-9.]", "", v) or "nan")
                rows.setdefault(section, []).append(row)
        elif not line.strip():
            header = None if section not in rows else header
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=data_root())
    parser.add_argument("--peers", type=Path, default=shared_root() / "benchmarks" / "peers.md")
    parser.add_argument(
        "--weights",
        type=Path,
        help="backbone weights (default: the shipped person-ReID backbone, as `track`)",
    )
    parser.add_argument(
        "--cues", nargs="+", default=["reid", "polycepta", "none"], help="default: %(default)s"
    )
    parser.add_argument(
        "--model", type=Path, help="Polycepta model for the polycepta cue (default: shipped)"
    )
    args = parser.parse_args()
    peers = peer_rows(args.peers)
    print("| sequence | tracker | " + " | ".join(COLUMNS) + " |")
    print("|---|---|" + "---|" * len(COLUMNS))
    with tempfile.TemporaryDirectory() as tmp:
        for name, rel in SEQUENCES.items():
            seq = args.data / rel
            ours = {}
            for cue in args.cues:
                out = Path(tmp) / cue
                cli(
                    [
                        "track",
                        str(seq),
                        "--cue",
                        cue,
                        *(["--weights", str(args.weights)] if args.weights else []),
                        "--out",
                        str(out),
                        "--quiet",
                    ]
                    + (["--model", str(args.model)] if args.model and cue == "polycepta" else [])
                )
                ours[f"polycepta track --cue {cue}"] = out
            result = evaluate([seq], ours)
            for label in ours:
                c = result.combined(label)
                print(
                    f"| {name} | **{label}** | "
                    + " | ".join(
                        f"{c[k]:.1f}" if k not in ("IDSW", "FP", "FN") else f"{c[k]}"
                        for k in COLUMNS
                    )
                    + " |"
                )
            rows = peers.get(name, [])
            picks = {}
            if rows:
                picks["best HOTA"] = max(rows, key=lambda r: r["HOTA"])
                picks["best IDF1"] = max(rows, key=lambda r: r["IDF1"])
                picks["fewest IDSW"] = min(rows, key=lambda r: r["IDSW"])
            for why, r in picks.items():
                print(
                    f"| {name} | {r['tracker']} ({why}) | "
                    + " | ".join(f"{r.get(k, float('nan')):g}" for k in COLUMNS)
                    + " |"
                )


if __name__ == "__main__":
    main()
