"""Tasks of `polycepta track` over a folder of sequences, built as the command builds them
(for tests that drive :func:`polycepta.commands.track_many.track_many` with their own
workers)."""

from __future__ import annotations

from pathlib import Path

from polycepta.cli import main


def random_options(cue: str):
    """The appearance options of the ``random_backbone`` fixture: it only has to run."""
    from polycepta.embedding.crops import CropConfig
    from polycepta.tracking.build import AppearanceOptions

    return AppearanceOptions(
        cue=cue, random_backbone=True, backend="torch", crop=CropConfig(64, 32), threads=1
    )


def tasks_for(dataset: Path, out: Path, cue: str = "none"):
    """(tasks, config, options, run options, settings digest) of ``track DATASET --out OUT``."""
    from polycepta.commands.track_inputs import InputOptions, load_inputs
    from polycepta.commands.track_many import settings_digest, tasks_of
    from polycepta.commands.track_one import OutputPlan, RunOptions
    from polycepta.tracking.config import TrackerConfig

    config, options = TrackerConfig(), random_options(cue)
    run_options = RunOptions(progress=False)
    inputs = load_inputs(dataset, InputOptions(needs_frames=cue != "none"), log=lambda _: None)
    plans = [OutputPlan(out / f"{item.name}.txt") for item in inputs]
    settings = settings_digest(config, options, run_options)
    return tasks_of(inputs, plans), config, options, run_options, settings


def result_files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(Path(folder).glob("*.txt"))}


def serial_files(dataset: Path, out: Path, *extra: str) -> dict[str, bytes]:
    """The result files of a plain serial ``polycepta track DATASET --cue none``."""
    assert main(["track", str(dataset), "--cue", "none", "--out", str(out), "--quiet", *extra]) == 0
    return result_files(out)


def temporary_files(folder: Path) -> list[Path]:
    return sorted(Path(folder).glob(".*.tmp"))
