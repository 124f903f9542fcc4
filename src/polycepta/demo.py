"""The built-in end-to-end job behind `polycepta demo`: data -> training -> tracking with each
cue -> TrackEval -> a table, a plot and a rendered video. No downloads, no arguments needed.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

from polycepta.appearance.checkpoint import load_polycepta, read_checkpoint, save_checkpoint
from polycepta.appearance.model import Polycepta
from polycepta.data.scenes import people_crossing_scenario
from polycepta.data.sequences import ObjectFilter, half_split
from polycepta.data.split import write_frame_window
from polycepta.data.synthetic import write_sequence
from polycepta.embedding.cache import build_cache
from polycepta.embedding.embedder import make_embedder
from polycepta.eval.metrics import evaluate
from polycepta.eval.report import format_table, write_csv
from polycepta.io.mot import load_sequence, read_seqinfo, write_results
from polycepta.tracking.build import AppearanceOptions, PrecomputedEmbedder, build_tracker
from polycepta.tracking.config import ReidConfig, TrackerConfig
from polycepta.tracking.sequence import track_sequence
from polycepta.train.context_fit import COVER_GATE, cover_gate_cell
from polycepta.train.dataset import DataConfig, load_training_data
from polycepta.train.loop import TrainConfig, train_polycepta

# The moving average at the context gate's rate for a clean crop: the two differ only where
# the context closes the gate (a covered crop), so the scene shows what the context does.
SAME_RATE_MOMENTUM = round(1.0 - 1.0 / (1.0 + math.exp(-COVER_GATE["bias"])), 4)
# Cues compared by the demo: (result-set name, cue, reid mode, reid momentum).
CUES = (
    ("none", "none", "ema", ReidConfig.momentum),
    ("reid-last", "reid", "last", ReidConfig.momentum),
    ("reid-ema", "reid", "ema", ReidConfig.momentum),
    ("reid-ema-0.95", "reid", "ema", SAME_RATE_MOMENTUM),
    ("reid-adaptive", "reid", "adaptive", ReidConfig.momentum),
    ("polycepta", "polycepta", "ema", ReidConfig.momentum),
    ("context-gate", "polycepta", "ema", ReidConfig.momentum),
)
# The rendered part of the synthetic test sequence (1-based, inclusive): its first five
# crossings, small enough for a GIF at a width where the ids can be read.
RENDER_FRAMES = (40, 140)
RENDER_WIDTH = 800
CUE_WORDS = {
    "none": "motion only (Kalman filter + IoU, ByteTrack's association)",
    "reid-last": "appearance: the track's last embedding",
    "reid-ema": "appearance: the moving average of the track's embeddings",
    "reid-adaptive": "appearance: Deep OC-SORT's average, which a low-scoring (occluded) "
    "detection barely moves",
    "polycepta": "appearance: the Polycepta state's predicted appearance",
    "reid-ema-0.95": f"appearance: the moving average at momentum {SAME_RATE_MOMENTUM}, the "
    "context gate's rate for a clean crop",
    "context-gate": "appearance: a memory whose update reads the crop's context, closed on "
    "a crop another box covers",
}


@dataclass(frozen=True)
class DemoConfig:
    out: Path = Path("polycepta-demo")
    data: Path | None = None  # a real sequence: train on its first half, track its second
    weights: Path | None = None
    epochs: int = 5
    seed: int = 0
    render: bool = True
    progress: bool = True


def _log(message: str) -> None:
    print(message, flush=True)


def _prepare_data(config: DemoConfig) -> tuple[Path, Path]:
    """(training sequence folder, test sequence folder)."""
    data_dir = config.out / "data"
    if config.data is None:
        train = write_sequence(
            data_dir, people_crossing_scenario(config.seed + 1, "SYN-TRAIN", 200), overwrite=True
        )
        test = write_sequence(
            data_dir, people_crossing_scenario(config.seed + 2, "SYN-TEST", 300), overwrite=True
        )
        return train, test
    info = read_seqinfo(Path(config.data) / "seqinfo.ini")
    first, second = half_split(info.length)
    return (
        write_frame_window(config.data, *first, data_dir / "train"),
        write_frame_window(config.data, *second, data_dir / "test"),
    )


def _embedder(config: DemoConfig):
    """The backbone named by ``config.weights``, else the person-ReID one shipped in the
    package: the demo always runs with learned appearance features."""
    return make_embedder("auto", config.weights, threads=2)


def run_demo(config: DemoConfig) -> dict:
    started = time.perf_counter()
    config.out.mkdir(parents=True, exist_ok=True)
    _log(f"[1/5] data -> {config.out / 'data'}")
    train_folder, test_folder = _prepare_data(config)
    embedder = _embedder(config)
    cache_dir = config.out / "cache"

    _log(f"[2/5] training Polycepta for {config.epochs} epochs on {train_folder.name}")
    model_path, train_seconds = _train_model(config, train_folder, embedder, cache_dir)

    _log(f"[3/5] tracking {test_folder.name} with each appearance cue")
    test = load_sequence(test_folder, with_gt=False)
    result_dirs, tables = _track_cues(config, test, embedder, cache_dir, model_path)

    _log("[4/5] evaluating with TrackEval")
    same = same_results({n: d / f"{test.info.name}.txt" for n, d in result_dirs.items()})
    result = _evaluate_cues(config, test_folder, result_dirs, same)

    if config.render:
        _log("[5/5] rendering")
        _render(config, test, tables)
    summary = {
        "seconds": time.perf_counter() - started,
        "train_seconds": train_seconds,
        "metrics": {n: result.combined(n) for n in result_dirs},
    }
    (config.out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    _log(
        f"done in {summary['seconds']:.0f} s: {config.out}/metrics.csv, metrics.png"
        + (", tracks.gif" if config.render else "")
    )
    return summary


def _train_model(config: DemoConfig, train_folder: Path, embedder, cache_dir: Path):
    """Train on the first half of ``train_folder``; returns (model path, training seconds)."""
    data = load_training_data(
        [train_folder],
        embedder,
        DataConfig(split="half", object_filter=ObjectFilter(classes=None), cache_dir=cache_dir),
        progress=config.progress,
    )
    model_path = config.out / "model.pt"
    t0 = time.perf_counter()
    train_polycepta(
        Polycepta(),
        data.train,
        data.validation,
        TrainConfig(epochs=config.epochs, seed=config.seed),
        model_path,
        metadata={"backbone_fingerprint": embedder.fingerprint, "demo": True},
        progress=config.progress,
    )
    train_seconds = time.perf_counter() - t0
    kept = read_checkpoint(model_path)["metadata"]["best_epoch"]  # what the trainer kept
    _log(f"      {len(data.train)} objects, {train_seconds:.1f} s, best epoch {kept}")
    return model_path, train_seconds


def _track_cues(config: DemoConfig, test, embedder, cache_dir: Path, model_path: Path):
    """Track ``test`` once per cue and write each result; returns (result dirs, track tables)
    by cue name."""
    # Embed the detections once: every cue's tracker reads the same cached features.
    cached = build_cache(test, embedder, cache_dir, include_det=True, progress=config.progress)
    precomputed = PrecomputedEmbedder(cached.det, embedder.crop, embedder.fingerprint)
    models = {"polycepta": model_path, "context-gate": _context_model(model_path)}
    result_dirs, tables = {}, {}
    for name, cue, mode, momentum in CUES:
        options = AppearanceOptions(
            cue=cue, reid_mode=mode, reid_momentum=momentum, model=models.get(name)
        )
        tracker = build_tracker(
            TrackerConfig(), options, test.info.frame_rate, embedder=precomputed
        )
        tables[name] = track_sequence(test, tracker, progress=False)
        result_dirs[name] = config.out / "results" / name
        write_results(result_dirs[name] / f"{test.info.name}.txt", tables[name])
    return result_dirs, tables


def _context_model(model_path: Path) -> Path:
    """The demo's trained cell with a context gate closed on covered crops
    (:data:`~polycepta.train.context_fit.COVER_GATE`), written beside it."""
    model, metadata = load_polycepta(model_path)
    path = model_path.with_name("context_gate.pt")
    save_checkpoint(path, cover_gate_cell(model), **{**metadata, "gate": COVER_GATE})
    return path


def same_results(files: dict[str, Path]) -> dict[str, str]:
    """{cue: the earlier cue whose result file is byte for byte the same} for every cue that
    tracked exactly as another (``files``: each cue's results, in the table's order)."""
    seen: dict[bytes, str] = {}
    same = {}
    for name, path in files.items():
        content = Path(path).read_bytes()
        if content in seen:
            same[name] = seen[content]
        else:
            seen[content] = name
    return same


def _evaluate_cues(config: DemoConfig, test_folder: Path, result_dirs: dict, same: dict):
    """TrackEval over every cue's results; writes metrics.csv and metrics.png and logs the
    tables (``same``: :func:`same_results`)."""
    result = evaluate([test_folder], result_dirs)
    table = format_table(result)
    write_csv(result, config.out / "metrics.csv")
    _plot(result, config.out / "metrics.png")
    if config.progress:
        _log(table)
    lines = cue_table(result, same) + reading_guide(config.render, synthetic=config.data is None)
    for line in lines:
        _log(line)
    return result


def _render(config: DemoConfig, test, tables: dict) -> None:
    from polycepta.render.config import RenderConfig
    from polycepta.render.render import render_comparison

    render_comparison(
        {"motion only": tables["none"], "reid (default)": tables["reid-ema"]},
        test.info,
        config.out / "tracks.gif",
        RenderConfig(max_width=RENDER_WIDTH),
        progress=config.progress,
        frame_range=RENDER_FRAMES if config.data is None else None,
    )


def cue_table(result, same: dict[str, str] | None = None) -> list[str]:
    """One row per cue: HOTA, IDF1, identity switches and, in words, what it did against
    motion only, or that it tracked exactly as another cue (``same``: :func:`same_results`;
    the full TrackEval table is in metrics.csv)."""
    same = same or {}
    base = result.combined("none")
    lines = [
        "",
        f"{'cue':<13} {'HOTA':>5} {'IDF1':>5} {'IDSW':>4}  what it did (against motion only)",
    ]
    for name in result.result_sets:
        c = result.combined(name)
        if name == "none":
            words = "the reference: " + CUE_WORDS[name]
        else:
            d_hota, d_sw = c["HOTA"] - base["HOTA"], c["IDSW"] - base["IDSW"]
            effect = "better" if d_hota > 0.05 else "worse" if d_hota < -0.05 else "no change"
            words = (
                f"HOTA {d_hota:+.1f} ({effect}), {abs(d_sw)} identity switches "
                f"{'fewer' if d_sw <= 0 else 'more'}; {CUE_WORDS.get(name, name)}"
            )
        if name in same:
            words = f"the very same tracks as {same[name]} (no better, no worse); " + words
        lines.append(f"{name:<13} {c['HOTA']:5.1f} {c['IDF1']:5.1f} {c['IDSW']:4d}  {words}")
    return lines


def reading_guide(render: bool, synthetic: bool = True) -> list[str]:
    """What the viewer sees in the demo's outputs (``synthetic``: the generated crossings;
    else a real sequence from ``--data``, rendered whole)."""
    lines = [""]
    if synthetic:
        lines += [
            "The scene: pairs of people in different clothes walk towards each other; where they",
            "meet, the far one is hidden and detections are lost for a frame or two, and half of",
            "the pairs turn back. Motion alone predicts a pass and gives each track to whoever",
            "walks on in its direction: for a pair that turned back that swaps the two identities.",
            "An appearance cue sees the clothes and keeps many of these identities (not all; it",
            "also at times hands the id of someone who just left to a newcomer close by).",
            "Twice a person walks slowly right in front of another, who stays detected half",
            "covered: those crops show the person in front. reid-ema-0.95 learns them as any",
            "crop; context-gate takes a clean crop in at the same rate, but a crop another box",
            "covers hardly at all (with that rule off it tracks this scene as reid-ema-0.95).",
        ]
    lines += [
        "metrics.png: the scores of each cue as bars (HOTA and IDF1 higher is better, identity",
        "switches lower).",
    ]
    if render:
        shown = (
            f"frames {RENDER_FRAMES[0]}-{RENDER_FRAMES[1]} (five crossings)"
            if synthetic
            else "the whole held-out part of the sequence"
        )
        lines += [
            f"tracks.gif: {shown}, motion only on the left, the default reid cue on the right;",
            "a box's colour and number are its track id: where a colour jumps from one person to",
            "another, the tracker swapped them.",
        ]
    return lines


def _plot(result, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result.result_sets)
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2))
    for ax, metric in zip(axes, ("HOTA", "IDF1", "IDSW"), strict=True):
        values = [result.combined(n)[metric] for n in names]
        colours = ["#888", "#6a9fd4", "#3a6fb0", "#4a7fc0", "#2a4f80", "#d4553a", "#a0302a"]
        colours = colours[: len(names)]
        bars = ax.bar(names, values, color=colours)
        ax.bar_label(bars, fmt="%.1f" if metric != "IDSW" else "%d", fontsize=8)
        ax.set_title(metric + (" (lower is better)" if metric == "IDSW" else ""))
        ax.tick_params(axis="x", rotation=20, labelsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
