"""`polycepta study` end to end: load the halves through the embedding cache, run the study
(and the cross-category experiment), write tables and figures."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import torch

from polycepta.data.sequences import ObjectFilter
from polycepta.embedding.embedder import Embedder
from polycepta.runs.engine import SERIAL, PoolConfig
from polycepta.study.cross import (
    CategoryData,
    CrossCategoryConfig,
    CrossResult,
    check_support,
    class_counts,
    load_category,
    run_cross_category,
)
from polycepta.study.plots import write_plots
from polycepta.study.report import write_reports
from polycepta.study.table import StudyConfig, StudyResult, Trainers, run_study
from polycepta.train.dataset import DataConfig, load_training_data

MODELS_FOLDER = "models"  # checkpoints of the trained rows, under the output folder


@dataclass(frozen=True)
class StudyRequest:
    """Everything `polycepta study` was asked for.

    data: sequence folders or dataset roots (half-val split of each).
    out: output folder (tables, figures, and the trained rows' checkpoints in ``models/``).
    model, reid: checkpoints evaluated as the full Polycepta row / the ReID row instead of
        training them.
    """

    data: tuple[Path, ...]
    out: Path = Path("study")
    study: StudyConfig = field(default_factory=StudyConfig)
    cross: CrossCategoryConfig | None = None
    model: Path | None = None
    reid: Path | None = None
    cache_dir: Path | None = None
    object_filter: ObjectFilter = field(default_factory=ObjectFilter)
    progress: bool = True
    # torch intra-op threads while training and evaluating. The cell's ops are tiny ((n, 24)
    # states, n ~ 20 objects): extra threads only add synchronisation, and on a loaded 2-core
    # machine 2 threads made an epoch 15x slower than 1 (spin-waiting OpenMP workers).
    # None leaves torch's setting alone.
    threads: int | None = 1
    pool: PoolConfig = SERIAL  # where the rows train: one task per row


@dataclass
class StudyOutcome:
    result: StudyResult
    cross: CrossResult | None
    files: list[Path]


def run_study_request(
    request: StudyRequest,
    embedder: Embedder,
    *,
    trainers: Trainers | None = None,
    log: Callable[[str], None] | None = None,
) -> StudyOutcome:
    """Run the study as requested; the cross-category support is checked before any training."""
    say = log or (lambda _message: None)
    trainers = trainers or Trainers()
    # Rows loaded or trained here are checked against / stamped with the embeddings' backbone.
    study = replace(request.study, backbone_fingerprint=embedder.fingerprint)
    request = replace(request, study=study)
    paths = list(request.data)
    counts = None
    if request.cross is not None:
        counts = class_counts(paths, request.object_filter)
        check_support(counts, request.cross)
    data = load_training_data(
        paths,
        embedder,
        DataConfig(split="half", object_filter=request.object_filter, cache_dir=request.cache_dir),
        progress=request.progress,
    )
    threads = torch.get_num_threads()
    if request.threads is not None:
        torch.set_num_threads(request.threads)  # one pool per process: set for the study only
    try:
        outcome = _run(request, embedder, data, counts, trainers, say)
    finally:
        torch.set_num_threads(threads)
    return outcome


def _run(request, embedder, data, counts, trainers, say) -> StudyOutcome:
    say(f"study: {len(data.train)} training objects, {len(data.validation)} held-out objects")
    preloaded = {k: p for k, p in (("full", request.model), ("reid", request.reid)) if p}
    workdir = Path(request.out) / MODELS_FOLDER
    result = run_study(
        data.train,
        data.validation,
        request.study,
        workdir,
        preloaded=preloaded,
        trainers=trainers,
        progress=request.progress,
        log=say,
        pool=request.pool,
    )
    cross = None
    if request.cross is not None:
        cross = _cross(request, embedder, data, result, counts, workdir, trainers, say)
    # The tracking comparison (`--tracking`) adds its section here, beside `cross`.
    files = write_reports(request.out, result, cross, data.sequences)
    files += write_plots(request.out, result)
    return StudyOutcome(result, cross, files)


def _cross(request, embedder, data, result, counts, workdir, trainers, say) -> CrossResult:
    cross = request.cross

    def category(cls: int) -> CategoryData:
        if (cls,) == request.object_filter.classes:  # the study's own objects: already loaded
            return CategoryData(cls, data.train, data.validation)
        return load_category(
            list(request.data),
            embedder,
            cls,
            request.object_filter,
            request.cache_dir,
            request.progress,
        )

    a, b = category(cross.train_class), category(cross.test_class)
    reuse = {}
    if (cross.train_class,) == request.object_filter.classes:
        # Models the study trained on exactly A's training objects (not a loaded --model).
        reuse = {
            r.key: (result.models[r.key], r.train)
            for r in result.rows
            if r.key in cross.rows and r.train is not None and r.train.source == "trained"
        }
    return run_cross_category(
        a,
        b,
        request.study,
        cross,
        counts,
        workdir,
        reuse=reuse,
        trainers=trainers,
        progress=request.progress,
        log=say,
    )
