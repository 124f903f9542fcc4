"""Choose tracker and fusion defaults on the *training* halves of the shared sequences.

    python bench/tune_tracker.py --grid GRID.json [--split train|val] [--weights W]

Every sequence with images is cut into its first half (train, where defaults are chosen) and
second half (validation, reported only). Detection embeddings are computed once per half
through the embedding cache, so a sweep only re-runs the tracker. Each grid point is a dict of
TrackerConfig / FusionConfig fields plus "cue" (none, reid-last, reid-ema, polycepta) and
optionally "model", "polycepta_read" and "reid_momentum"; the table prints combined HOTA /
IDF1 / IDSW per point over the halves. ``--workers N`` (``--ray-address``) scores N points at
once on Ray, one task per point; each worker builds the embeddings once.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import hashlib
import json
import tempfile
from pathlib import Path

import numpy as np

from paths import data_root
from polycepta.appearance.reading import DEFAULT_READ
from polycepta.commands.common import add_pool_args, pool_from
from polycepta.data.sequences import half_split
from polycepta.data.split import write_frame_window
from polycepta.embedding.cache import build_cache
from polycepta.eval.metrics import evaluate
from polycepta.io.frames import auto_decode_reduce, read_image
from polycepta.io.mot import (
    ScoreRule,
    apply_score_rule,
    auto_score_rule,
    find_sequences,
    load_sequence,
    read_seqinfo,
    write_results,
)
from polycepta.runs.engine import run_tasks
from polycepta.tracking.build import (
    AppearanceOptions,
    PrecomputedEmbedder,
    build_embedder,
    build_tracker,
)
from polycepta.tracking.camera_motion import PrecomputedMotion, SparseFlowMotion
from polycepta.tracking.config import (
    RETIRED_FUSION_FIELDS,
    FusionConfig,
    ReidConfig,
    TrackerConfig,
    fusion_from_dict,
)
from polycepta.tracking.sequence import track_sequence

PER_SEQUENCE = ("HOTA", "IDF1", "IDSW", "AssA", "DetA", "MOTA")
MAIN_SEQUENCES = ("MOT16-09", "PETS09-S2L1", "TUD-Campus", "TUD-Stadtmitte")
FUSION_FIELDS = {f.name for f in dataclasses.fields(FusionConfig)} | set(RETIRED_FUSION_FIELDS)


def halves(data: Path, out: Path, part: str) -> list[Path]:
    """The sequences with images cut to their training or validation half, or whole."""
    folders = []
    for folder in find_sequences(data):
        info = read_seqinfo(folder / "seqinfo.ini")
        if info.image_dir is None or not info.image_dir.is_dir():
            continue
        if part == "full":
            folders.append(folder)
            continue
        first, second = half_split(info.length)
        window = first if part == "train" else second
        folders.append(write_frame_window(folder, *window, out / part))
    return folders


def camera_affines(seq, store: Path, cache: dict) -> np.ndarray:
    """(T, 2, 3) frame-to-frame camera motion of a sequence, measured once from its images
    as ``track`` measures it (decoded at the same reduction), kept in ``store`` (never beside
    the data, which may be shared)."""
    info = seq.info
    motion = SparseFlowMotion()
    # The estimate's settings in the name: affines of other settings are never reused.
    settings = hashlib.sha1(repr(motion.config).encode()).hexdigest()[:10]
    path = store / f"{info.name}-{info.length}-{settings}.npy"
    if info.name not in cache:
        if path.is_file():
            cache[info.name] = np.load(path)
        else:
            reduce = auto_decode_reduce(info.height)
            cache[info.name] = np.stack(
                [
                    motion.estimate(
                        read_image(info.image_path(f), reduce),
                        1.0 / reduce,
                        seq.det.detections(f)[:, :4],
                    )
                    for f in range(1, info.length + 1)
                ]
            )
            store.mkdir(parents=True, exist_ok=True)
            np.save(path, cache[info.name])
    return cache[info.name]


def config_of(point: dict) -> tuple[TrackerConfig, AppearanceOptions]:
    point = dict(point)
    point.pop("score_rule", None)
    cue = point.pop("cue", "none")
    model = point.pop("model", None)
    reid_model = point.pop("reid_model", None)
    reid_onnx = point.pop("reid_onnx", None)
    read = point.pop("polycepta_read", DEFAULT_READ)
    momentum = point.pop("reid_momentum", ReidConfig.momentum)
    fusion = {k: point.pop(k) for k in list(point) if k in FUSION_FIELDS}
    config = TrackerConfig(**point, fusion=fusion_from_dict(fusion))
    return config, AppearanceOptions(
        cue=cue,  # every spelling AppearanceOptions takes: none, reid-last, reid-ema, ...
        model=Path(model) if model else None,
        reid_model=Path(reid_model) if reid_model else None,
        reid_onnx=Path(reid_onnx) if reid_onnx else None,
        polycepta_read=read,
        reid_momentum=momentum,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--data",
        type=Path,
        default=data_root(),
    )
    parser.add_argument("--grid", type=Path, required=True)
    parser.add_argument(
        "--split",
        choices=("train", "val", "full"),
        default="train",
        help="training halves (choose here), held-out halves, or the full sequences",
    )
    parser.add_argument("--weights", type=Path, help="backbone (default: the shipped one)")
    parser.add_argument("--cache-dir", type=Path, default=None)
    parser.add_argument("--halves-dir", type=Path, default=Path(tempfile.gettempdir()) / "halves")
    parser.add_argument("--json", type=Path, help="write the table as JSON lines")
    add_pool_args(parser, "grid point")
    args = parser.parse_args()
    pool = pool_from(args)

    sequences = []
    for folder in halves(args.data, args.halves_dir, args.split):
        # Raw scores: each grid point applies its own score rule ("score_rule", default auto).
        sequences.append((folder, load_sequence(folder, with_gt=False, score_rule=None)))
    grid = json.loads(args.grid.read_text())
    print(f"{len(sequences)} {args.split} halves; {len(grid)} grid points")
    motion_store = args.halves_dir / "camera_motion" / args.split
    make = functools.partial(PointScorer, sequences, args.weights, args.cache_dir, motion_store)
    rows = [None] * len(grid)
    for index, row in run_tasks(make, grid, pool):
        rows[index] = row
        c, point = row, row["point"]
        main_seqs = {k: v for k, v in row["per_sequence"].items() if k in MAIN_SEQUENCES}
        print(
            f"{json.dumps(point):70s} HOTA {c['HOTA']:5.1f} IDF1 {c['IDF1']:5.1f} "
            f"MOTA {c['MOTA']:5.1f} IDSW {c['IDSW']:4d}  "
            + " ".join(
                f"{k[:8]}:{v['HOTA']:.1f}/{v['IDF1']:.1f}/{v['IDSW']}" for k, v in main_seqs.items()
            ),
            flush=True,
        )
    if args.json:
        args.json.write_text("".join(json.dumps(r) + "\n" for r in rows))


class PointScorer:
    """Scores one grid point per call (a worker of ``run_tasks``): the halves tracked with the
    point's settings, then TrackEval over them."""

    def __init__(self, sequences, weights: Path | None, cache_dir: Path | None, motion_store: Path):
        self.sequences, self.weights, self.cache_dir = sequences, weights, cache_dir
        self.motion_store = motion_store  # camera motion measured once per sequence
        self.precomputed: dict[str, list[PrecomputedEmbedder]] = {}
        self.affines: dict[str, np.ndarray] = {}

    def embedders_for(self, options: AppearanceOptions) -> list[PrecomputedEmbedder]:
        """Each half's detection embeddings by the backbone the cue runs (a Polycepta model
        trained with --finetune-backbone brings its own), computed once through the cache."""
        key = f"polycepta:{options.model}" if options.cue == "polycepta" else ""
        key = f"onnx:{options.reid_onnx}" if options.reid_onnx else key
        if key not in self.precomputed:
            embedder = build_embedder(dataclasses.replace(options, weights=self.weights))
            self.precomputed[key] = []
            for _folder, seq in self.sequences:
                cached = build_cache(
                    seq, embedder, self.cache_dir, include_det=True, progress=False
                )
                self.precomputed[key].append(
                    PrecomputedEmbedder(cached.det, embedder.crop, embedder.fingerprint)
                )
        return self.precomputed[key]

    def __call__(self, point: dict) -> dict:
        sequences = self.sequences
        with tempfile.TemporaryDirectory() as tmp:
            config, options = config_of(point)
            result_dir = Path(tmp) / "p"
            if options.cue == "none":
                pres = [None] * len(sequences)
            else:
                pres = self.embedders_for(options)
            for (_folder, raw), pre in zip(sequences, pres, strict=True):
                rule = point.get("score_rule", "auto")
                rule = auto_score_rule(raw.det.score) if rule == "auto" else ScoreRule(**rule)
                seq = dataclasses.replace(raw, det=apply_score_rule(raw.det, rule))
                tracker = build_tracker(config, options, seq.info.frame_rate, embedder=pre)
                if config.camera_motion != "none":
                    affines = camera_affines(seq, self.motion_store, self.affines)
                    tracker.camera_motion = PrecomputedMotion(affines)
                write_results(
                    result_dir / f"{seq.info.name}.txt",
                    track_sequence(seq, tracker, progress=False),
                )
            res = evaluate([f for f, _ in sequences], {"p": result_dir})
            per = {
                s: {k: res.get("p", s, k) for k in PER_SEQUENCE}
                for s in res.sequences
                if s != "COMBINED"
            }
            c = res.combined("p")
            return {
                "point": point,
                "HOTA": c["HOTA"],
                "IDF1": c["IDF1"],
                "MOTA": c["MOTA"],
                "IDSW": c["IDSW"],
                "per_sequence": per,
            }


if __name__ == "__main__":
    main()
