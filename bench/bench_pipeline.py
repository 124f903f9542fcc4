"""The paper's efficiency table on a real sequence: a thin wrapper around ``polycepta bench``.

    python bench/bench_pipeline.py [SEQ] [--frames N] [--threads 2] [--backend auto|torch|onnx]
        [--model FILE] [--weights FILE] [--json FILE] [--markdown FILE]

SEQ defaults to MOT16/train/MOT16-09 under bench/paths.py: data_root(); the
backbone weights to $POLYCEPTA_BACKBONE_WEIGHTS, the user cache dir, or the shared weights file
next to the data. All measuring lives in :mod:`polycepta.profiling`.
"""

from __future__ import annotations

import os
import sys

from paths import data_root
from polycepta.cli import main

if __name__ == "__main__":
    os.environ.setdefault("POLYCEPTA_DATA", str(data_root()))  # `bench`'s default SEQ root
    sys.exit(main(["bench", *sys.argv[1:]]))
