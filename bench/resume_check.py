"""Ctrl-C in the middle of `polycepta track --workers 2 --skip-existing`, then the same command.

Tracks the shared sequences serially (the reference), then on 2 Ray workers, sends SIGINT
(what Ctrl-C sends) once 3 result files exist, and reports: the exit status, the finished
files, any temporary file left, the ledger's lines, Ray processes left running; then runs the
same command again and reports what it skipped and whether every file equals the serial one.

    python bench/resume_check.py [--out /tmp/resume_check] [--after 3]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from paths import data_root
from polycepta.runs.ledger import LEDGER_NAME

SOURCES = ("MOT15/train", "MOT16/train-first30", "MOT15/train-first500")


def _argv(out: Path, *extra: str) -> list[str]:
    sources = [str(data_root() / s) for s in SOURCES]
    return [sys.executable, "-m", "polycepta.cli", "track", *sources, "--out", str(out),
            "--quiet", *extra]  # fmt: skip


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("/tmp/resume_check"), help="work folder")
    p.add_argument("--after", type=int, default=3, help="Ctrl-C after this many results")
    args = p.parse_args()
    serial, out = args.out / "serial", args.out / "workers"
    subprocess.run(_argv(serial), check=True, capture_output=True)
    argv = _argv(out, "--workers", "2", "--skip-existing")
    # A child of a non-interactive shell ignores SIGINT; give it Ctrl-C's default back.
    process = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    while len(list(out.glob("*.txt"))) < args.after and process.poll() is None:
        time.sleep(0.2)
    process.send_signal(signal.SIGINT)
    sent = time.time()
    process.communicate()
    print(f"exit {process.returncode}, {time.time() - sent:.1f} s after Ctrl-C")
    print("result files:", sorted(p.name for p in out.glob("*.txt")))
    print("temporary files left:", sorted(p.name for p in out.glob(".*")))
    print("ledger lines:", len((out / LEDGER_NAME).read_text().splitlines()))
    time.sleep(3)
    left = subprocess.run(["pgrep", "-f", "site-packages/ray/"], capture_output=True, text=True)
    print("Ray processes left:", left.stdout.split())
    again = subprocess.run(argv, capture_output=True, text=True, check=True)
    print("re-run:", [line for line in again.stdout.splitlines() if "skipping" in line])
    names = sorted(p.name for p in serial.glob("*.txt"))
    same = sum((out / n).read_bytes() == (serial / n).read_bytes() for n in names)
    print(f"identical to the serial run: {same} of {len(names)}; load {os.getloadavg()}")
    return 0 if same == len(names) else 1


if __name__ == "__main__":
    sys.exit(main())
