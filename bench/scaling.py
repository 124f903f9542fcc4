"""`polycepta track` over every shared sequence: serial against Ray workers, same files.

For each cue (default: motion only and the default reid cue) runs, one after another:
serial (no Ray), ``--workers 2`` (a local Ray instance started by the command), and
``--ray-address`` to a Ray head this script starts (``ray start --head``, the machine's CPUs)
with ``--workers 1`` and ``--workers 2`` (Ray's start-up then paid once, outside), over the
shared sequences with frames (MOT15 train and first 500 frames, MOT16-09, the six 30-frame
MOT16 cuts; plus ADL-Rundle-6, annotations only, for motion only). Reports the wall time of
each command, frames/s overall, the load average (``uptime``) before and after, whether every
result file is byte-identical to the serial run's, and from the ledger each worker's
start-up and each video's seconds and CPU seconds (for the model in docs/scaling.md).

    python bench/scaling.py [--cues none reid] [--json scaling.json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import socket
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


RAY_PORT = 6391


def _run(sources: list[Path], cue: str, workers: int | None, out: Path, cluster: bool) -> dict:
    argv = [sys.executable, "-m", "polycepta.cli", "track", *map(str, sources)]
    argv += ["--cue", cue, "--out", str(out), "--quiet"]
    if workers is not None:
        argv += ["--workers", str(workers)]
    if cluster:
        argv += ["--ray-address", f"127.0.0.1:{RAY_PORT}"]
    before = _load()
    started = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - started
    ledger = [json.loads(line) for line in (out / LEDGER_NAME).read_text().splitlines()]
    frames = sum(entry["frames"] for entry in ledger)
    return {
        "workers": f"{workers}{' on the running head' if cluster else ''}" if workers else "serial",
        "wall_s": round(wall, 2),
        "frames": frames,
        "frames_per_s": round(frames / wall, 2),
        "load_before": before,
        "load_after": _load(),
        "startup_s": [e["startup"] for e in ledger if e["startup"] > 0],
        "videos": {e["name"]: [e["frames"], e["seconds"], e["cpu_seconds"]] for e in ledger},
    }


@contextlib.contextmanager
def _ray_head(ray: str):
    """A Ray head on this machine for the ``--ray-address`` runs, stopped through its own
    process (``ray start --block`` stops the Ray processes it started when interrupted)."""
    head = [ray, "start", "--head", f"--port={RAY_PORT}", "--disable-usage-stats", "--block"]
    process = subprocess.Popen(head, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 180
        while time.time() < deadline:
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", RAY_PORT)):
                break
            time.sleep(1)
        time.sleep(5)  # the GCS answers before the raylet has registered its CPUs
        yield
    finally:
        process.send_signal(signal.SIGTERM)  # SIGINT leaves it running
        process.wait(timeout=120)


def _compared(serial: Path, sources, cue: str, n: int, cluster: bool, tmp: Path) -> dict:
    out = tmp / f"{cue}-{n}-{'head' if cluster else 'local'}"
    row = {"cue": cue, **_run(sources, cue, n, out, cluster)}
    row["identical"] = _same_files(serial, out)
    print(json.dumps(row), flush=True)
    return row


def _same_files(a: Path, b: Path) -> bool:
    names = sorted(p.name for p in a.glob("*.txt"))
    return names == sorted(p.name for p in b.glob("*.txt")) and all(
        (a / n).read_bytes() == (b / n).read_bytes() for n in names
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cues", nargs="+", default=["none", "reid"], help="default: none reid")
    p.add_argument("--json", type=Path, default=Path("scaling.json"), help="results file")
    args = p.parse_args()
    # Ray 2.59+ guards a cluster started by `ray start` with a token (~/.ray/auth_token);
    # its clients, the --ray-address runs, must be in the same mode.
    os.environ["RAY_AUTH_MODE"] = "token"
    rows = []
    ray = str(Path(sys.executable).with_name("ray"))
    with tempfile.TemporaryDirectory() as tmp:
        for cue in args.cues:
            extra = MOTION_ONLY_EXTRA if cue == "none" else ()
            sources = [data_root() / s for s in (*WITH_FRAMES, *extra)]
            serial = Path(tmp) / f"{cue}-serial"
            rows.append({"cue": cue, **_run(sources, cue, None, serial, False), "identical": True})
            print(json.dumps(rows[-1]), flush=True)
            rows.append(_compared(serial, sources, cue, 2, False, Path(tmp)))
            with _ray_head(ray):  # after the local run: a head running here is not for it
                rows += [_compared(serial, sources, cue, n, True, Path(tmp)) for n in (1, 2)]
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
