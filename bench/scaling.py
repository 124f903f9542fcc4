"""`polycepta track` over every shared sequence: serial against Ray workers, same files.

For each cue (default: motion only and the default reid cue) runs, one after another:
serial (no Ray), ``--workers 1`` and ``--workers 2`` (a local Ray instance each), over the
shared sequences with frames (MOT15 train and first 500 frames, MOT16-09, the six 30-frame
MOT16 cuts; plus ADL-Rundle-6, annotations only, for motion only). Reports the wall time of
each command, frames/s overall, the load average (``uptime``) before and after, whether every
result file is byte-identical to the serial run's, and from the ledger each worker's
start-up and each video's seconds (for the model in docs/scaling.md).

    python bench/scaling.py [--cues none reid] [--workers 1 2] [--json scaling.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from paths import data_root
from polycepta.runs.ledger import LEDGER_NAME

WITH_FRAMES = ("MOT15/train", "MOT15/train-first500", "MOT16/train", "MOT16/train-first30")
MOTION_ONLY_EXTRA = ("MOT15/train-annotations-only",)


def _load() -> str:
    return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def _run(sources: list[Path], cue: str, workers: int | None, out: Path) -> dict:
    argv = [sys.executable, "-m", "polycepta.cli", "track", *map(str, sources)]
    argv += ["--cue", cue, "--out", str(out), "--quiet"]
    if workers is not None:
        argv += ["--workers", str(workers)]
    before = _load()
    started = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - started
    ledger = [json.loads(line) for line in (out / LEDGER_NAME).read_text().splitlines()]
    frames = sum(entry["frames"] for entry in ledger)
    return {
        "workers": workers or "serial",
        "wall_s": round(wall, 2),
        "frames": frames,
        "frames_per_s": round(frames / wall, 2),
        "load_before": before,
        "load_after": _load(),
        "startup_s": [e["startup"] for e in ledger if e["startup"] > 0],
        "videos": {e["name"]: [e["frames"], e["seconds"]] for e in ledger},
    }


def _same_files(a: Path, b: Path) -> bool:
    names = sorted(p.name for p in a.glob("*.txt"))
    return names == sorted(p.name for p in b.glob("*.txt")) and all(
        (a / n).read_bytes() == (b / n).read_bytes() for n in names
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cues", nargs="+", default=["none", "reid"], help="default: none reid")
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="default: 1 2")
    p.add_argument("--json", type=Path, default=Path("scaling.json"), help="results file")
    args = p.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for cue in args.cues:
            extra = MOTION_ONLY_EXTRA if cue == "none" else ()
            sources = [data_root() / s for s in (*WITH_FRAMES, *extra)]
            serial = Path(tmp) / f"{cue}-serial"
            rows.append({"cue": cue, **_run(sources, cue, None, serial), "identical": True})
            print(json.dumps(rows[-1]), flush=True)
            for n in args.workers:
                out = Path(tmp) / f"{cue}-{n}"
                row = {"cue": cue, **_run(sources, cue, n, out)}
                row["identical"] = _same_files(serial, out)
                rows.append(row)
                print(json.dumps(row), flush=True)
    args.json.write_text(json.dumps(rows, indent=1))
    print("\n| cue | workers | wall s | frames/s | identical to serial | load before -> after |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['cue']} | {r['workers']} | {r['wall_s']} | {r['frames_per_s']} | "
            f"{'yes' if r['identical'] else 'NO'} | {r['load_before']} -> {r['load_after']} |"
        )
    return 0 if all(r["identical"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
