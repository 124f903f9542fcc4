"""`polycepta track` over many inputs: one task per video or sequence on the pool of
:mod:`polycepta.runs.engine`, the backbone and model loaded once per worker, each input's
files written (atomically) by the worker that tracked it, one progress bar over all inputs,
and every finished input recorded in the output folder's :class:`~polycepta.runs.ledger.Ledger`
so that ``--skip-existing`` skips it on a re-run with the same settings.

Tasks are independent: a worker's result for an input is the serial run's, byte for byte (the
same code, the same threads), in whatever order the inputs finish.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from polycepta.commands.track_inputs import TrackInput
from polycepta.commands.track_one import OutputPlan, RunOptions, track_input
from polycepta.runs.engine import PoolConfig, run_tasks
from polycepta.runs.ledger import Ledger, digest, file_digest


@dataclass(frozen=True)
class TrackTask:
    """One input to track, where its files go, and the digest of what it is made from."""

    item: TrackInput
    plan: OutputPlan
    input_digest: str


@dataclass(frozen=True)
class TaskOutcome:
    """What a worker reports for a finished input: its frames, result rows, seconds spent
    (start-up excluded) and CPU seconds of its process in that time (every thread: what the
    input cost, whatever else ran on the machine), the lines it would have printed, and with
    a worker's first input the seconds the worker took to start (loading the backbone and
    model; else 0)."""

    name: str
    frames: int
    rows: int
    seconds: float
    log: tuple[str, ...]
    startup: float = 0.0
    cpu_seconds: float = 0.0


class InputWorker:
    """A worker of a many-input run: the tracker factory (backbone, model, cue) built once,
    then one input per call. ``live``: print its lines as they come (a worker in the
    command's own process), else return them with the outcome (a Ray worker's output is
    not the user's terminal)."""

    def __init__(self, config, options, run_options: RunOptions, live: bool = False):
        started = time.perf_counter()
        from polycepta.tracking.build import TrackerFactory

        self.factory = TrackerFactory(config, options)
        self.run_options, self.live = run_options, live
        self.startup = time.perf_counter() - started  # reported once, with the first input

    def __call__(self, task: TrackTask) -> TaskOutcome:
        from tqdm import tqdm

        remove_partial_files(task.plan)  # of an attempt whose worker was killed
        lines: list[str] = []
        started, cpu = time.perf_counter(), time.process_time()
        log = tqdm.write if self.live else lines.append
        rows = track_input(task.item, self.factory, task.plan, self.run_options, log)
        seconds, cpu = time.perf_counter() - started, time.process_time() - cpu
        frames = task.item.sequence.info.length
        startup, self.startup = self.startup, 0.0
        name = task.item.name
        return TaskOutcome(name, frames, rows, seconds, tuple(lines), startup, cpu)


def remove_partial_files(plan: OutputPlan) -> None:
    """Temporary files an atomic write of ``plan``'s files left behind when its process was
    killed (a kill skips the clean-up; the finished files are never partial)."""
    for target in (plan.results, plan.render, plan.diagnostics):
        if target is not None and target.parent.is_dir():
            for stale in target.parent.glob(f".{target.name}.*.tmp"):
                stale.unlink(missing_ok=True)


def settings_digest(config, options, run_options: RunOptions, extra: dict | None = None) -> str:
    """What an input's results depend on besides the input itself: the tracker config, the
    appearance options and the bytes of every model file they name (the shipped ones when
    none is named), how frames are decoded, the package version, and ``extra``."""
    import polycepta
    from polycepta.appearance.checkpoint import DEFAULT_MODEL
    from polycepta.embedding.weights import ENV_WEIGHTS, SHIPPED_BACKBONE

    weights = options.weights or os.environ.get(ENV_WEIGHTS) or SHIPPED_BACKBONE
    files = {
        "weights": None if options.random_backbone else _existing_digest(weights),
        "model": _existing_digest(options.model or DEFAULT_MODEL)
        if options.cue == "polycepta"
        else None,
        "reid_model": file_digest(options.reid_model),
        "reid_onnx": file_digest(options.reid_onnx),
    }
    return digest(
        {
            "version": polycepta.__version__,
            "config": dataclasses.asdict(config),
            # Threads only change the speed (embeddings are bit-identical on 1 and 2 threads).
            "options": {**dataclasses.asdict(options), "threads": None},
            "files": files,
            "decode_reduce": run_options.decode_reduce,
            "extra": extra or {},
        }
    )


def _existing_digest(path) -> str | None:
    return file_digest(path) if path is not None and Path(path).is_file() else None


def input_digest(item: TrackInput, plan: OutputPlan) -> str:
    """What one input is: its sequence description, the detections as tracked (scores
    mapped), the video file (size and time) or detector, and where its files go. The frames'
    pixels are not read: edited images of the same names and sizes are not noticed."""
    seq = item.sequence
    det = hashlib.sha256()
    if seq.det is not None:
        for column in (seq.det.frame, seq.det.box, seq.det.score, seq.det.cls):
            det.update(column.tobytes())
    video = None
    if item.video is not None:
        stat = Path(item.video.path).stat()
        video = [str(item.video.path), stat.st_size, stat.st_mtime_ns]
    detector = None
    if item.detector is not None:
        detector = [file_digest(item.detector.path), item.detector.min_score]
    return digest(
        {
            "info": dataclasses.asdict(seq.info),
            "det": det.hexdigest() if seq.det is not None else None,
            "score_rule": str(seq.score_rule),
            "video": video,
            "detector": detector,
            # The results file by name (the ledger is its folder's); the other files as given.
            "plan": [plan.results.name, plan.render, plan.diagnostics],
        }
    )


def track_many(
    tasks: list[TrackTask],
    make_worker: Callable[[], Callable[[TrackTask], TaskOutcome]],
    pool: PoolConfig,
    settings: str,
    skip_existing: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> list[TaskOutcome]:
    """Track every task not already finished (with ``skip_existing``) on ``pool``; returns
    the outcomes in the order the inputs finished. Every finished input is recorded in the
    ledger of its results' folder, also without ``skip_existing`` (a later run may skip it).
    Files of inputs left unfinished (an error, Ctrl-C) are removed, never left partial."""
    from tqdm import tqdm

    ledgers: dict[Path, Ledger] = {}

    def ledger_of(task: TrackTask) -> Ledger:
        folder = task.plan.results.parent
        return ledgers.setdefault(folder, Ledger(folder))

    todo = tasks
    if skip_existing:
        todo = [t for t in tasks if not ledger_of(t).is_done(t.item.name, settings, t.input_digest)]
        if len(todo) < len(tasks):
            log(f"skipping {len(tasks) - len(todo)} of {len(tasks)} inputs finished before")
    outcomes: list[TaskOutcome] = []
    bar = tqdm(total=len(todo), unit="video", desc="tracking", disable=not progress)
    started, frames = time.perf_counter(), 0
    # closing: an interrupt between two results stops the workers before the clean-up below.
    results = contextlib.closing(run_tasks(make_worker, todo, pool))
    try:
        with results as finished:
            for index, outcome in finished:
                _finished(ledger_of(todo[index]), todo[index], outcome, settings)
                outcomes.append(outcome)
                frames += outcome.frames
                for line in outcome.log:
                    (tqdm.write if progress else log)(line)
                bar.update(1)
                bar.set_postfix_str(f"{frames / (time.perf_counter() - started):.1f} frames/s")
    finally:
        bar.close()
        for task in todo:
            remove_partial_files(task.plan)
    return outcomes


def _finished(ledger: Ledger, task: TrackTask, outcome: TaskOutcome, settings: str) -> None:
    """Record a finished input, with what its worker measured."""
    ledger.record(
        task.item.name,
        settings,
        task.input_digest,
        task.plan.results,
        frames=outcome.frames,
        seconds=round(outcome.seconds, 3),
        startup=round(outcome.startup, 3),
        cpu_seconds=round(outcome.cpu_seconds, 3),
    )


def tasks_of(inputs: list[TrackInput], plans: list[OutputPlan]) -> list[TrackTask]:
    """One task per input, with the digest that identifies it in the ledger."""
    return [TrackTask(i, p, input_digest(i, p)) for i, p in zip(inputs, plans, strict=True)]


def worker_factory(config, options, run_options: RunOptions, live: bool = False):
    """The picklable ``make_worker`` of :func:`track_many` for these settings."""
    return functools.partial(InputWorker, config, options, run_options, live)


def summary_line(outcomes: list[TaskOutcome], seconds: float) -> str:
    """Inputs, frames and frames/s of a run over ``seconds`` of wall time, and the slowest
    worker start-up (loading the backbone and model)."""
    frames = sum(o.frames for o in outcomes)
    startups = [o.startup for o in outcomes if o.startup > 0]
    started = ""
    if startups:
        workers = f"{len(startups)} worker{'s' if len(startups) > 1 else ''}"
        started = f"; {workers} started in {max(startups):.1f} s at most"
    return (
        f"{len(outcomes)} inputs, {frames} frames in {seconds:.1f} s: "
        f"{frames / max(seconds, 1e-9):.1f} frames/s overall{started}"
    )
