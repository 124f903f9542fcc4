"""Camera-motion settings tracked: the moving-camera cuts scored, the static sequences compared.

    python bench/camera_motion_tracks.py [--variant JSON ...] [--cue none --cue reid]

For each cue, `polycepta track` runs without camera motion ("off"), then with
``camera_motion: sparse`` once per variant (a dict of
:class:`~polycepta.tracking.camera_motion.CameraMotionConfig` fields; ``{}`` is the
defaults). TrackerConfig names only the method, so each variant is handed to the tracker by
replacing the estimate it builds. Printed: HOTA / AssA / IDF1 / IDSW / MOTA of the four
moving-camera MOT16 cuts combined, and for each static sequence whether its result file is
byte-identical to "off" (else its HOTA / IDF1 / IDSW against off's).
"""

from __future__ import annotations

import argparse
import dataclasses
import filecmp
import functools
import json
import tempfile
from pathlib import Path

from paths import data_root
from polycepta.cli import main as cli
from polycepta.eval.metrics import evaluate

MOVING = [f"MOT16/train-first30/MOT16-{n}" for n in ("05", "10", "11", "13")]
STATIC = [
    "MOT15/train/TUD-Campus",
    "MOT15/train/TUD-Stadtmitte",
    "MOT15/train-first500/PETS09-S2L1",
    "MOT16/train/MOT16-09",
]


def track(seqs: list[Path], options: list[str], out: Path, variant: dict | None) -> Path:
    """`polycepta track` of every sequence into ``out``; ``variant``: the estimate's settings
    (None: no camera motion)."""
    import polycepta.tracking.tracker as tracker_module
    from polycepta.tracking.camera_motion import CameraMotionConfig, SparseFlowMotion

    original = tracker_module.SparseFlowMotion
    if variant is not None:
        config = dataclasses.replace(CameraMotionConfig(), **variant)
        tracker_module.SparseFlowMotion = functools.partial(SparseFlowMotion, config)
    cmc = out.parent / f"{out.name}-cmc.json"
    cmc.write_text(json.dumps({"camera_motion": "none" if variant is None else "sparse"}))
    extra = ["--tracker-config", str(cmc)]
    try:
        for seq in seqs:
            argv = ["track", str(seq), *options, *extra, "--out", str(out), "--quiet"]
            if cli(argv) != 0:
                raise SystemExit(f"polycepta {' '.join(argv)} failed")
    finally:
        tracker_module.SparseFlowMotion = original
    return out


def fmt(c: dict) -> str:
    return f"{c['HOTA']:.1f} / {c['AssA']:.1f} / {c['IDF1']:.1f} / {c['IDSW']} / {c['MOTA']:.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", action="append", type=json.loads, help="JSON dict")
    parser.add_argument("--cue", action="append", help="default: none and reid (the default)")
    parser.add_argument("--no-static", action="store_true", help="the moving cuts only")
    args = parser.parse_args()
    data = data_root()
    moving = [data / s for s in MOVING]
    static = [] if args.no_static else [data / s for s in STATIC]
    variants = args.variant or [{}]
    with tempfile.TemporaryDirectory() as tmp:
        for cue in args.cue or ["none", "reid"]:
            runs = {"off": None, **{json.dumps(v): v for v in variants}}
            outs = {}
            for i, (label, variant) in enumerate(runs.items()):
                out = Path(tmp) / f"{cue}-{i}"
                outs[label] = track(moving + static, ["--cue", cue], out, variant)
            result = evaluate(moving, outs)
            for label, out in outs.items():
                line = f"cue {cue:5s} {label:55s} cuts {fmt(result.combined(label))}"
                for seq in static:
                    name = f"{seq.name}.txt"
                    if filecmp.cmp(out / name, outs["off"] / name, shallow=False):
                        line += f"  {seq.name}: same"
                    else:
                        line += f"  {seq.name}: {static_scores(seq, out, outs['off'])}"
                print(line, flush=True)


def static_scores(seq: Path, out: Path, off: Path) -> str:
    """HOTA / IDF1 / IDSW of one sequence's results against those without camera motion."""
    name = f"{seq.name}.txt"
    result = evaluate([seq], {"on": out / name, "off": off / name})
    on, base = result.combined("on"), result.combined("off")
    return (
        f"{on['HOTA']:.1f}/{on['IDF1']:.1f}/{on['IDSW']} (off {base['HOTA']:.1f}/"
        f"{base['IDF1']:.1f}/{base['IDSW']})"
    )


if __name__ == "__main__":
    main()
