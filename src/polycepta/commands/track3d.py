"""`polycepta track3d`: 3D tracking on KITTI tracking (LiDAR 3D detections, optional 2D ones
and images), writing KITTI result files that `polycepta eval --benchmark KITTI` scores."""

from __future__ import annotations

import argparse
import dataclasses
import fnmatch
import inspect
import re
from pathlib import Path

from polycepta.commands.common import (
    add_backbone_args,
    check_output_folder,
    cue_argument,
    writing,
)
from polycepta.tracking.config import CUE_SPELLINGS

SPLITS = ("val", "training")
# Tracker3DConfig fields that have a fixed set of values (cost3d.COST_NAMES, kept import-free).
_COSTS = ("dist", "iou_bev", "iou_3d", "giou_bev", "giou_3d")
_CHOICES = {"cost": _COSTS, "output_box": ("kalman", "detection")}
# An ``Attributes:`` entry of a Google-style docstring: four-space indent, "name[, name]: text".
# A name may be a pattern ("*_std: ..." documents every field ending in _std).
_ENTRY = re.compile(r"^    ([*a-z_0-9]+(?:, [*a-z_0-9]+)*): (.*)$")


def field_help(cls) -> dict[str, str]:
    """Field name -> its text in the class docstring's ``Attributes:`` section (entries
    ``name: text``, ``a, b: text`` or ``*_std: text``, continued on deeper-indented lines):
    the options' help is the one documentation of the fields, written once."""
    doc = inspect.getdoc(cls) or ""
    if "Attributes:" not in doc:
        return {}
    texts: dict[str, str] = {}
    names: list[str] = []
    for line in doc.split("Attributes:", 1)[1].splitlines():
        entry = _ENTRY.match(line)
        if entry:
            names = [n.strip() for n in entry.group(1).split(",")]
            for n in names:
                texts[n] = entry.group(2).strip()
        elif line.startswith(" " * 8) and names:
            for n in names:
                texts[n] += " " + line.strip()
    fields = [f.name for f in dataclasses.fields(cls)]
    for pattern in [n for n in texts if "*" in n]:
        for name in fnmatch.filter(fields, pattern):
            texts.setdefault(name, texts[pattern])
    return texts


def _config_options(p: argparse.ArgumentParser, cls, prefix: str = "") -> None:
    """One option per scalar field of a config dataclass (``--max-age``, ``--fusion2d-...``),
    default None (= the dataclass default, shown in the help with the field's doc)."""
    texts = field_help(cls)
    for f in dataclasses.fields(cls):
        default = f.default
        if isinstance(default, bool):
            kind = {"action": argparse.BooleanOptionalAction}
        elif isinstance(default, (int, float, str)):
            kind = {"type": type(default), "choices": _CHOICES.get(f.name)}
        else:
            continue  # nested configs get their own prefixed options
        name = f"--{prefix}{f.name.replace('_', '-')}"
        text = texts.get(f.name, "").replace("%", "%%")
        help_text = f"{text} (default {default})".strip()
        p.add_argument(name, dest=f"cfg_{prefix}{f.name}", default=None, **kind, help=help_text)


def add_parser(sub: argparse._SubParsersAction) -> None:
    from polycepta.tracking3d.config3d import Fusion2DConfig, Tracker3DConfig
    from polycepta.tracking3d.presets import GENERIC, preset_names

    p = sub.add_parser(
        "track3d",
        help="3D tracking on KITTI tracking (LiDAR detections, optional 2D detections/images)",
        description=(
            "Track cars in 3D on a KITTI tracking root (calib/SSSS.txt, pose/SSSS.txt, "
            "gt/evaluate_tracking.seqmap.SPLIT) with a 3D Kalman filter in world coordinates "
            "and the paper's gated fusion. Writes OUT/data/SSSS.txt in KITTI tracking format "
            "(2D box = projected 3D box, clipped to the image). Without --images the "
            "appearance term is off (gamma_p = 0). Every Tracker3DConfig field is an option."
        ),
    )
    p.add_argument(
        "root",
        type=Path,
        metavar="KITTI_ROOT",
        help="KITTI tracking root: calib/, pose/, gt/evaluate_tracking.seqmap.SPLIT",
    )
    p.add_argument(
        "--det3d",
        type=Path,
        required=True,
        metavar="DIR",
        help="3D detections, DIR/SSSS.txt (frame type -1 -1 alpha x1 y1 x2 y2 h w l "
        "x y z ry score)",
    )
    p.add_argument(
        "--det2d",
        type=Path,
        metavar="DIR",
        help="2D detections DIR/SSSS.txt (frame,x1,y1,x2,y2,score): the 2D+3D setting",
    )
    p.add_argument(
        "--images",
        type=Path,
        metavar="DIR",
        help="images DIR/image_02/SSSS/NNNNNN.png: crops of the projected boxes feed "
        "the appearance cue",
    )
    p.add_argument("--split", choices=SPLITS, default="val", help="seqmap to run (default val)")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("results3d"),
        help="result folder (default: ./results3d)",
    )
    p.add_argument(
        "--cue",
        type=cue_argument,
        default="polycepta",
        metavar="{" + ",".join(CUE_SPELLINGS) + "}",
        help="appearance cue when --images is given (default polycepta)",
    )
    p.add_argument("--model", type=Path, help="Polycepta checkpoint for --cue polycepta")
    p.add_argument(
        "--preset",
        choices=preset_names(),
        help="settings chosen for a detector on the KITTI training sequences "
        f"(src/polycepta/tracking3d/presets/NAME.json), printed when used; any option "
        f"overrides one of them. Default: the {GENERIC} preset with score cuts from the "
        "run's score distribution (40th percentile: high and new-track cut, 20th: low cut)",
    )
    add_backbone_args(p)
    _config_options(p, Tracker3DConfig)
    _config_options(p, Fusion2DConfig, prefix="fusion2d-")
    p.add_argument("--quiet", action="store_true", help="no per-sequence lines")
    p.set_defaults(run=run)


def given_options(args: argparse.Namespace, cls, prefix: str = "") -> dict:
    """Field -> value of the config options given on the command line (``cls``'s fields)."""
    names = (f.name for f in dataclasses.fields(cls))
    values = {n: getattr(args, f"cfg_{prefix}{n}", None) for n in names}
    return {n: v for n, v in values.items() if v is not None}


def config_from(args: argparse.Namespace, settings: dict | None = None, fusion: dict | None = None):
    """Tracker3DConfig from ``settings`` / ``fusion`` (Tracker3DConfig / Fusion2DConfig fields,
    e.g. a preset's) overridden by the options that were given (the rest: the defaults)."""
    from polycepta.structures import PolyceptaError
    from polycepta.tracking3d.config3d import Fusion2DConfig, Tracker3DConfig

    try:
        fusion2d = Fusion2DConfig(
            **{**(fusion or {}), **given_options(args, Fusion2DConfig, "fusion2d-")}
        )
        chosen = {**(settings or {}), **given_options(args, Tracker3DConfig)}
        return Tracker3DConfig(**chosen, fusion2d=fusion2d)
    except (TypeError, ValueError) as exc:
        raise PolyceptaError(f"bad tracker option: {exc}") from None


def resolve_config(args: argparse.Namespace, scores):
    """The run's Tracker3DConfig and the lines that say where each setting came from:
    ``--preset``'s file, or (none given) the generic preset with score cuts from ``scores``
    (every 3D detection score of the run) and a hint naming the preset whose folder names
    match ``--det3d``; then the options given."""
    from polycepta.tracking3d.config3d import Fusion2DConfig, Tracker3DConfig
    from polycepta.tracking3d.presets import GENERIC, load_preset, preset_for_folder, score_rule

    preset = load_preset(args.preset or GENERIC)
    fused = args.det2d is not None
    settings = preset.settings | preset.with_det2d if fused else dict(preset.settings)
    notes = [preset.describe(fused)]
    if args.preset is None:
        rule = score_rule(scores)
        settings |= rule
        cuts = ", ".join(f"{k}={v:.3g}" for k, v in rule.items())
        notes.append(f"score cuts from this run's scores (40th / 20th percentile): {cuts}")
        fits = preset_for_folder(args.det3d)
        if fits is not None:
            notes.append(f"hint: --preset {fits} was chosen for detections like {args.det3d}")
    overrides = {**given_options(args, Tracker3DConfig)}
    overrides |= {
        f"fusion2d_{k}": v for k, v in given_options(args, Fusion2DConfig, "fusion2d-").items()
    }
    if overrides:
        notes.append("options given: " + ", ".join(f"{k}={v}" for k, v in overrides.items()))
    return config_from(args, settings, preset.fusion2d), notes


def seqmap_path(root: Path, split: str) -> Path:
    """``ROOT/gt/evaluate_tracking.seqmap.SPLIT`` (or directly under ROOT)."""
    name = f"evaluate_tracking.seqmap.{split}"
    for candidate in (root / "gt" / name, root / name):
        if candidate.is_file():
            return candidate
    from polycepta.structures import InputError

    raise InputError(root / "gt" / name, "seqmap not found")


def build_cue(args: argparse.Namespace):
    """The appearance cue: none without --images; else the one --cue names, wired by the 2D
    tracker's builder (one place decides how a cue is assembled)."""
    from polycepta.tracking.cues import NoAppearance

    if args.images is None or args.cue == "none":
        return NoAppearance()
    from polycepta.tracking.build import AppearanceOptions, TrackerFactory
    from polycepta.tracking.config import TrackerConfig

    options = AppearanceOptions(
        cue=args.cue, model=args.model, weights=args.weights, backend=args.backend
    )
    return TrackerFactory(TrackerConfig(), options).cue


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from polycepta.io.kitti3d import read_seqmap
    from polycepta.structures import InputError
    from polycepta.tracking3d.sequence3d import load_sequence3d, run_sequence, write_lines
    from polycepta.tracking3d.tracker3d import Tracker3D

    config_from(args)  # a bad option fails before any file is read
    if not args.det3d.is_dir():
        raise InputError(args.det3d, "3D detection folder not found")
    check_output_folder(args.out)
    names = read_seqmap(seqmap_path(args.root, args.split))
    seqs = [load_sequence3d(args.root, args.det3d, n, args.det2d, args.images) for n in names]
    config, notes = resolve_config(args, np.concatenate([s.det.score for s in seqs] or [[]]))
    print("\n".join(notes))
    tracker = Tracker3D(config, build_cue(args))
    seconds, frames = 0.0, 0
    for name, seq in zip(names, seqs, strict=True):
        lines, spent, n = run_sequence(seq, tracker)
        seconds, frames = seconds + spent, frames + n
        out = args.out / "data" / f"{name}.txt"
        with writing(out):
            write_lines(out, lines)
        if not args.quiet:
            ids = len({line.split()[1] for line in lines})
            print(f"{name}: {n} frames, {len(lines)} boxes, {ids} tracks -> {out}")
    rate = frames / seconds if seconds > 0 else float("inf")
    print(f"tracker alone: {frames} frames in {seconds:.3f} s = {rate:.0f} frames/s")
    return 0
