"""Tracking one input of `polycepta track` (a sequence or a video) and writing its files;
typed options only, so that it can be called once per input by any driver."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from polycepta.commands.common import writing
from polycepta.commands.track_inputs import TrackInput


@dataclass(frozen=True)
class OutputPlan:
    """Where one input's files go.

    Attributes:
        results: the MOTChallenge results file.
        render: the rendered video (.mp4/.gif) or frame folder, or None.
        diagnostics: the CSV of every match, or None.
    """

    results: Path
    render: Path | None = None
    diagnostics: Path | None = None


@dataclass(frozen=True)
class RunOptions:
    """How one input is tracked.

    Attributes:
        progress: show progress bars.
        decode_reduce: image-folder frames decoded this many times smaller (None: auto).
        label: the caption of rendered frames.
    """

    progress: bool = True
    decode_reduce: int | None = None
    label: str = "polycepta"


def track_input(
    item: TrackInput,
    factory,
    plan: OutputPlan,
    options: RunOptions = RunOptions(),
    log: Callable[[str], None] = print,
) -> int:
    """Detect (a video with a detector), track ``item`` with a tracker of ``factory`` (a
    :class:`~polycepta.tracking.build.TrackerFactory`) and write the files of ``plan``.
    Returns the number of result rows."""
    from polycepta.io.mot import write_results
    from polycepta.tracking.sequence import MatchDiagnostics, track_sequence

    seq = item.sequence
    if item.detector is not None:
        seq.det, seq.score_rule = _detect(item, options, log)
        log(f"{seq.info.name}: detection scores: {seq.score_rule}")
    diagnostics = MatchDiagnostics() if plan.diagnostics is not None else None
    tracker = factory.tracker(seq.info.frame_rate)
    results = track_sequence(
        seq,
        tracker,
        progress=options.progress,
        diagnostics=diagnostics,
        frame_source=item.video,
        decode_reduce=options.decode_reduce,
    )
    with writing(plan.results):
        plan.results.parent.mkdir(parents=True, exist_ok=True)
        write_results(plan.results, results)
    tracks = len(set(results.track_id.tolist()))
    log(f"{seq.info.name}: {len(results)} boxes, {tracks} tracks -> {plan.results}")
    if factory.options.cue != "none":
        log(f"  {fusion_line(tracker)}")
    if plan.render is not None:
        _render(item, results, plan.render, options)
        log(f"  rendered -> {plan.render}")
    if diagnostics is not None:
        _write_diagnostics(plan.diagnostics, diagnostics)
        log(f"  diagnostics: {len(diagnostics)} matches -> {plan.diagnostics}")
    return len(results)


def _detect(item: TrackInput, options: RunOptions, log):
    """(detections of every frame of the video by ``item.detector``, the score rule in
    words): a first pass over the video."""
    from polycepta.detection.yolo_onnx import detect_frames

    spec = item.detector
    which = "the shipped person detector" if spec.shipped else spec.path.name
    log(f"{item.sequence.info.name}: detecting people with {which}")
    detector = spec.load()
    det = detect_frames(item.video, detector, progress=options.progress)
    return det, f"detector confidences >= {detector.min_score:g}, as they are"


def fusion_line(tracker) -> str:
    """The fusion weight the tracker uses at its frame rate, and where it comes from
    (``FusionConfig.alpha`` is the weight at low frame rates; see ``alpha_high``)."""
    used, given = tracker.fusion, tracker.config.fusion
    low, high = given.frame_rates
    source = (
        f"alpha {given.alpha:g} up to {low:g} fps, alpha_high {given.alpha_high:g} from "
        f"{high:g} fps, log-linear between"
        if given.alpha_high is not None
        else "alpha at every frame rate"
    )
    return f"fusion: alpha {used.alpha:.4f} at {tracker.frame_rate:g} fps ({source})"


def _render(item: TrackInput, results, target: Path, options: RunOptions) -> None:
    from polycepta.render.config import RenderConfig
    from polycepta.render.render import render_sequence

    source = item.video if item.video is not None else item.sequence.info
    with writing(target):
        render_sequence(
            results, source, target, RenderConfig(), progress=options.progress,
            label=options.label,
        )  # fmt: skip


def _write_diagnostics(path: Path, diagnostics) -> None:
    from polycepta.tracking.sequence import write_diagnostics_csv

    with writing(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        write_diagnostics_csv(path, diagnostics)
