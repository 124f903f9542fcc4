"""Tracking with the context gate against the hand-made baselines, one sequence left out.

    python bench/gate_loso.py --work DIR [--grid-features F,F] [--cache-dir C] [--leave-out SEQ ...]

For each left-out sequence S (default: MOT16-09, PETS09-S2L1, TUD-Campus, TUD-Stadtmitte):
the context gate is chosen on the training halves of every other sequence
(``gate_search.py --grid --leave-out S``; the MOT16 cuts always train), the best hand-made
baseline on those same training halves (HOTA, then fewer ID switches), and every frame of S
is tracked with motion only, the chosen baseline, the default cue, today's shipped polycepta
and the fold's context gate (``tune_tracker.py --split full``). Nothing of S chooses anything.
Prints one table row per fold and the sums; the runs' JSON lines stay in DIR.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from paths import data_root
from polycepta.io.mot import find_sequences

HERE = Path(__file__).resolve().parent
FOLDS = ("MOT16-09", "PETS09-S2L1", "TUD-Campus", "TUD-Stadtmitte")
# The hand-made baselines (every reid mode; the moving averages swept over momentum).
BASELINES = [
    {"cue": "reid-last"},
    *({"cue": "reid-ema", "reid_momentum": m} for m in (0.8, 0.85, 0.9, 0.93, 0.95, 0.97)),
    *({"cue": "reid-adaptive", "reid_momentum": m} for m in (0.9, 0.95)),
    {"cue": "reid-gallery"},
]


def name_of(point: dict) -> str:
    """A grid point in words: the cue, and the momentum or the model where given."""
    extra = point.get("reid_momentum") or (Path(point["model"]).stem if "model" in point else "")
    return f"{point['cue']} {extra}".strip()


def best(rows: list[dict]) -> dict:
    """The row with the highest combined HOTA, then the fewest switches."""
    return max(rows, key=lambda r: (round(r["HOTA"], 1), -r["IDSW"]))


def _root(work: Path, name: str, keep) -> Path:
    """A data root holding the sequences ``keep`` accepts, each a folder of symbolic links to
    the sequence's files (the sequence finder does not follow a linked folder)."""
    root = work / name
    for folder in find_sequences(data_root()):
        if not keep(folder.name):
            continue
        (root / folder.name).mkdir(parents=True, exist_ok=True)
        for item in folder.iterdir():
            link = root / folder.name / item.name
            if not link.exists():
                link.symlink_to(item.resolve())
    return root


def _tune(root: Path, split: str, grid: list[dict], out: Path, cache_dir) -> list[dict]:
    """tune_tracker.py over ``root`` (cached in ``out``: a rerun reads the JSON lines)."""
    if not out.exists():
        grid_file = out.with_suffix(".grid.json")
        grid_file.write_text(json.dumps(grid))
        command = [sys.executable, str(HERE / "tune_tracker.py"), "--data", str(root),
                   "--grid", str(grid_file), "--split", split, "--json", str(out),
                   "--halves-dir", str(out.parent / f"halves_{out.stem}")]  # fmt: skip
        if cache_dir:
            command += ["--cache-dir", str(cache_dir)]
        subprocess.run(command, check=True)
    return [json.loads(line) for line in out.read_text().splitlines()]


def fold(left: str, work: Path, cache_dir, features: str | None = None) -> dict:
    """One left-out sequence: the chosen baseline and S's rows."""
    model = work / f"context_gate_without_{left}.pt"
    if not model.exists():
        command = [sys.executable, str(HERE / "gate_search.py"), "--grid", "--out", str(model),
                   "--leave-out", left]  # fmt: skip
        if cache_dir:
            command += ["--cache-dir", str(cache_dir)]
        if features:
            command += ["--grid-features", features]
        subprocess.run(command, check=True)
    others = _root(work, f"without_{left}", lambda n: n != left)
    baselines = work / f"baselines_without_{left}.jsonl"
    training = _tune(others, "train", BASELINES, baselines, cache_dir)
    chosen = best(training)["point"]
    grid = [{"cue": "none"}, chosen, {"cue": "reid"}, {"cue": "polycepta"},
            {"cue": "polycepta", "model": str(model)}]  # fmt: skip
    alone = _root(work, f"only_{left}", lambda n: n == left)
    rows = _tune(alone, "full", grid, work / f"full_{left}.jsonl", cache_dir)
    names = ["motion only", f"best baseline ({name_of(chosen)})", "reid (default)",
             "polycepta (shipped)", "polycepta, context gate"]  # fmt: skip
    return {"left": left, "rows": dict(zip(names, rows, strict=True))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--cache-dir", type=Path)
    parser.add_argument("--leave-out", nargs="+", default=list(FOLDS))
    parser.add_argument("--grid-features", help="gate_search.py's --grid-features")
    args = parser.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    folds = [fold(left, args.work, args.cache_dir, args.grid_features) for left in args.leave_out]
    kinds = ["motion only", "best baseline", "reid (default)", "polycepta (shipped)",
             "polycepta, context gate"]  # fmt: skip
    print("| left out | " + " | ".join(kinds) + " |")
    print("|---|" + "---|" * len(kinds))
    sums = {k: [0, 0.0] for k in kinds}
    for f in folds:
        cells = []
        for kind, (label, row) in zip(kinds, f["rows"].items(), strict=True):
            cells.append(f"{row['HOTA']:.1f} / {row['IDF1']:.1f} / {row['IDSW']}"
                         + (f" ({label[15:-1]})" if kind == "best baseline" else ""))  # fmt: skip
            sums[kind][0] += row["IDSW"]
            sums[kind][1] += row["HOTA"] / len(folds)
        print(f"| {f['left']} | " + " | ".join(cells) + " |")
    print("| mean HOTA / sum IDSW | "
          + " | ".join(f"{h:.1f} / {s}" for s, h in sums.values()) + " |")  # fmt: skip


if __name__ == "__main__":
    main()
