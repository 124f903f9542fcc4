"""Frames per second of the 3D tracker alone on KITTI val (``Tracker3D.update`` and the ghost
removal, as ``track3d``'s "tracker alone" line; reading and preparing frames not counted).

    python bench/kitti3d_speed.py --detector pointrcnn [--preset NAME | --settings JSON]

``--settings`` (Tracker3DConfig changes) needs no preset module, so the same script times
older code: ``git archive COMMIT src | tar -x -C /tmp/old`` and
``PYTHONPATH=/tmp/old/src python bench/kitti3d_speed.py --settings ...``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from paths import data_root
from polycepta.io.kitti3d import read_seqmap
from polycepta.tracking3d.config3d import Tracker3DConfig
from polycepta.tracking3d.sequence3d import load_sequence3d, prepare_frames, track_frames
from polycepta.tracking3d.tracker3d import Tracker3D


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, default=data_root() / "KITTI-tracking")
    parser.add_argument("--detector", required=True)
    parser.add_argument("--preset", help="a track3d preset (default: the detector's)")
    parser.add_argument("--settings", help="Tracker3DConfig changes as JSON, instead")
    args = parser.parse_args()
    if args.settings:
        changes = json.loads(args.settings)
    else:
        from polycepta.tracking3d.presets import load_preset

        changes = load_preset(args.preset or args.detector).settings
    config = Tracker3DConfig(**changes)
    names = read_seqmap(args.root / "gt" / "evaluate_tracking.seqmap.val")
    folder = args.root / "det" / args.detector
    frames = [prepare_frames(load_sequence3d(args.root, folder, n), config)[0] for n in names]
    seconds = sum(track_frames(Tracker3D(config), f)[1] for f in frames)
    count = sum(len(f) for f in frames)
    print(f"{args.detector}: {count} frames in {seconds:.3f} s = {count / seconds:.0f} frames/s")


if __name__ == "__main__":
    main()
