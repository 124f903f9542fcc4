"""The appearance-quality study (paper: Quantitative Appearance-State Evolution, Table I, and
the learning ablations), on held-out objects.

Every trained row is trained by the project's own trainers (``train_polycepta``,
``train_reid``) on the same training objects, with the same TrainConfig (epochs, seed,
optimiser, sampler) except the one field a learning ablation changes, from the same seeded
initialisation; then all rows are evaluated on the same validation objects.

Model selection: the trainers validate every epoch on the validation objects and keep the
best epoch (mean margin over ``TrainConfig.validation_gaps``), which is how the shipped model
is made; ``select="best"`` evaluates that epoch and reports it next to the row. Epoch 0 is the
identity initialisation, X_hat = X_t: a row whose best epoch is 0 *is* the raw embedding, and
says so. Selecting on the objects the table is computed on favours the trained rows a little;
``select="last"`` evaluates the last epoch instead and removes that bias.

Layout: rows in :mod:`.study_rows`, statistics in :mod:`.study_metrics`, the cross-category
experiment in :mod:`.study_cross`, tables in :mod:`.study_report`, figures in
:mod:`.study_plots`.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from polycepta.appearance.checkpoint import (
    check_model_backbone,
    load_polycepta,
    load_reid,
    read_checkpoint,
)
from polycepta.appearance.model import Polycepta
from polycepta.appearance.reid import ReidHead
from polycepta.data.quality import (
    ema_estimates,
    gap_quality,
    raw_estimates,
    recurrent_estimates,
)
from polycepta.data.sequences import ObjectSequence
from polycepta.runs.engine import SERIAL, PoolConfig, run_tasks
from polycepta.structures import PolyceptaError
from polycepta.study.metrics import (
    CopresentPairs,
    GapMetrics,
    LifetimeCurve,
    SimilarityStats,
    Windows,
    copresent_pairs,
    lifetime_curve,
    pair_similarity,
    summarize_gap,
    window_quality,
)
from polycepta.study.rows import (
    DEFAULT_ROWS,
    EMA,
    POLYCEPTA,
    RAW,
    REID,
    ROW_BY_KEY,
    RowSpec,
    select_rows,
)
from polycepta.train.loop import TrainConfig, train_polycepta
from polycepta.train.reid import train_reid

SELECTIONS = ("best", "last")


@dataclass(frozen=True)
class StudyConfig:
    """What the study computes.

    gaps: frames between the estimate and the appearance it is compared with (1 = next frame;
        15 and 30 = after half a second and a second at 30 fps, as when a track was lost).
    windows: the start/end windows of P50 and P10 (see :class:`Windows`).
    rows: row keys or groups (:data:`~polycepta.study.rows.ROW_GROUPS`).
    train: the one TrainConfig of every trained row (the learning ablations change one field).
    select: "best" (the trainers' best epoch on validation) or "last" epoch; see module doc.
    curve_gap, curve_bin, curve_min_pairs: the lifetime figure's gap, bin width in frames, and
        the fewest pairs a bin needs to be drawn (percentiles of a handful of pairs are noise).
    similarity_at: the shared frame of the "at frame" co-present similarity (paper: 10th).
    backbone_fingerprint: the backbone of the objects' embeddings (set from the embedder by
        :func:`polycepta.study.run.run_study_request`): loaded rows must have been trained on
        it, trained rows record it, as tracking requires. None: no check.
    """

    gaps: tuple[int, ...] = (1, 15, 30)
    windows: Windows = field(default_factory=Windows)
    rows: tuple[str, ...] = DEFAULT_ROWS
    train: TrainConfig = field(default_factory=TrainConfig)
    select: str = "best"
    curve_gap: int = 1
    curve_bin: int = 5
    curve_min_pairs: int = 5
    similarity_at: int = 10
    backbone_fingerprint: str | None = None

    def __post_init__(self) -> None:
        if not self.gaps or min(self.gaps) < 1:
            raise PolyceptaError("study gaps must be positive frame counts")
        if self.select not in SELECTIONS:
            raise PolyceptaError(f"select must be one of {SELECTIONS}, got {self.select!r}")
        select_rows(self.rows)  # fails early on an unknown row name


@dataclass(frozen=True)
class Trainers:
    """The training functions (the project's; tests substitute recording fakes)."""

    polycepta: Callable = train_polycepta
    reid: Callable = train_reid


@dataclass
class Estimates:
    """One method's outputs over the evaluated objects, in flat order.

    estimates: (E, d) estimate of the future appearance made at each appearance.
    targets: (E, d) true appearances in the same space; None = the raw embeddings.
    states: (E, d_s) appearance states (Polycepta rows), else None.
    by_gap: {k: (E, d)} what the method expects k frames ahead when that differs from
        ``estimates`` (the memory cell's readout, ours), else None.
    """

    estimates: np.ndarray
    targets: np.ndarray | None = None
    states: np.ndarray | None = None
    by_gap: dict[int, np.ndarray] | None = None

    def at(self, gap: int) -> np.ndarray:
        """The estimates for a target ``gap`` frames ahead, (E, d)."""
        return self.estimates if self.by_gap is None else self.by_gap[gap]


@dataclass(frozen=True)
class TrainInfo:
    """Where a row's model came from. source: "trained" or "loaded <path>"."""

    source: str
    best_epoch: int | None
    evaluated_epoch: int | None
    epochs: int | None
    seconds: float
    checkpoint: str | None


@dataclass
class RowResult:
    """One method evaluated: Table I figures per gap, the lifetime curve, co-present cosines
    ("estimate" for every row, "state" for Polycepta rows)."""

    key: str
    label: str
    gaps: dict[int, GapMetrics]
    curve: LifetimeCurve
    similarity: dict[str, SimilarityStats]
    train: TrainInfo | None = None

    @property
    def epoch_note(self) -> str:
        """ "-" (free), "3/5", "0/5 = raw" (selection kept the identity init), "loaded"."""
        info = self.train
        if info is None:
            return "-"
        if info.source != "trained":
            return "loaded"
        note = f"{info.evaluated_epoch}/{info.epochs}"
        return f"{note} = raw" if info.evaluated_epoch == 0 else note


@dataclass
class StudyResult:
    config: StudyConfig
    rows: list[RowResult]
    train_objects: int
    validation_objects: int
    seconds: float
    models: dict[str, torch.nn.Module] = field(default_factory=dict, repr=False)


def method_estimates(
    spec: RowSpec,
    model: torch.nn.Module | None,
    objects: list[ObjectSequence],
    gaps: tuple[int, ...] = (),
) -> Estimates:
    """Run a row's method over ``objects`` (a Polycepta cell frame by frame from H_0 = 0); a
    memory cell is also read for every gap of ``gaps``."""
    if spec.kind == RAW:
        return Estimates(raw_estimates(objects))
    if spec.kind == EMA:
        return Estimates(ema_estimates(objects))
    if spec.kind == REID:
        with torch.no_grad():
            embedded = model.eval()(torch.from_numpy(raw_estimates(objects))).numpy()
        return Estimates(embedded, targets=embedded)  # ReID compares its own embeddings
    model.eval()
    estimates, states = recurrent_estimates(model.step, objects, model.config.state_width)
    states = states[:, : model.config.d_state]  # H only: the study's state measures
    by_gap = None
    if getattr(model, "use_memory", False):
        from polycepta.train.memory_fit import memory_readouts

        by_gap = memory_readouts(model, objects, gaps)
    return Estimates(estimates, states=states, by_gap=by_gap)


def evaluated_gaps(config: StudyConfig) -> tuple[int, ...]:
    """Every gap a row is evaluated at: the table's and the lifetime curve's."""
    return tuple(sorted(set(config.gaps) | {config.curve_gap}))


def evaluate_estimates(
    spec: RowSpec,
    objects: list[ObjectSequence],
    outputs: Estimates,
    config: StudyConfig,
    pairs: CopresentPairs | None = None,
) -> RowResult:
    """Table I figures, the lifetime curve and co-present cosines of one method's outputs."""
    gaps = {}
    for gap in evaluated_gaps(config):
        windowed, n_window = window_quality(
            objects, outputs.at(gap), gap, config.windows, outputs.targets
        )
        if gap == config.curve_gap:
            curve = lifetime_curve(
                windowed.similarity, windowed.lifetime, config.curve_bin, config.curve_min_pairs
            )
        if gap in config.gaps:
            overall = gap_quality(objects, outputs.at(gap), gap, outputs.targets)
            gaps[gap] = summarize_gap(overall, windowed, config.windows, n_window)
    pairs = copresent_pairs(objects) if pairs is None else pairs
    similarity = {"estimate": pair_similarity(outputs.estimates, pairs, config.similarity_at)}
    if outputs.states is not None:
        similarity["state"] = pair_similarity(outputs.states, pairs, config.similarity_at)
    return RowResult(spec.key, spec.label, gaps, curve, similarity)


def train_row(
    spec: RowSpec,
    train: list[ObjectSequence],
    validation: list[ObjectSequence],
    config: StudyConfig,
    checkpoint: Path,
    trainers: Trainers | None = None,
    progress: bool = True,
) -> tuple[torch.nn.Module, TrainInfo]:
    """Train a row's model from the study's seeded initialisation; returns the selected model
    (see ``StudyConfig.select``) in eval mode and where it came from."""
    trainers = trainers or Trainers()
    train_config = replace(config.train, **spec.train_changes)
    metadata = {"study_row": spec.key, "train_objects": len(train)}
    if config.backbone_fingerprint is not None:
        metadata["backbone_fingerprint"] = config.backbone_fingerprint
    torch.manual_seed(train_config.seed)  # the same initial parameters for every row
    started = time.perf_counter()
    if spec.kind == POLYCEPTA:
        model = Polycepta(spec.model)
        history = trainers.polycepta(
            model, train, validation, train_config, checkpoint, metadata, progress=progress
        )
    elif spec.kind == REID:
        model = ReidHead()
        history = trainers.reid(
            model, train, validation, train_config, checkpoint, metadata, progress=progress
        )
    else:
        raise ValueError(f"row {spec.key!r} is not trained")
    seconds = time.perf_counter() - started
    scored = [e for e in history if not math.isnan(e.score)]
    best = max(scored, key=lambda e: e.score).epoch if scored else history[-1].epoch
    evaluated = history[-1].epoch
    if config.select == "best":
        load = load_polycepta if spec.kind == POLYCEPTA else load_reid
        model, saved = load(checkpoint)
        evaluated = best = int(saved.get("best_epoch", best))
    info = TrainInfo("trained", best, evaluated, train_config.epochs, seconds, str(checkpoint))
    return model.eval(), info


def load_row_model(
    spec: RowSpec, path: Path, fingerprint: str | None = None
) -> tuple[torch.nn.Module, TrainInfo]:
    """A row's model from a checkpoint (``--model`` / ``--reid``), refused when it was trained
    on another backbone than ``fingerprint`` (the study's embeddings)."""
    model, saved = load_polycepta(path) if spec.kind == POLYCEPTA else load_reid(path)
    if fingerprint is not None:
        check_model_backbone(saved, fingerprint, what=f"{spec.label} ({path})")
    best = saved.get("best_epoch")
    epochs = (saved.get("train_config") or {}).get("epochs")
    return model, TrainInfo(f"loaded {path}", best, best, epochs, 0.0, str(path))


def run_study(
    train: list[ObjectSequence],
    validation: list[ObjectSequence],
    config: StudyConfig,
    workdir: Path,
    *,
    preloaded: dict[str, Path] | None = None,
    trainers: Trainers | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    pool: PoolConfig = SERIAL,
) -> StudyResult:
    """Train (or load) and evaluate every selected row; checkpoints go to ``workdir``.

    train, validation: objects of the training and the held-out parts (e.g. the two halves).
    preloaded: row key -> checkpoint to evaluate instead of training that row.
    pool: where the rows run, one task per row (:mod:`polycepta.runs.engine`; rows are
        independent: each trains from the same seeded initialisation).
    """
    if not validation:
        raise PolyceptaError("the study needs held-out objects: none in the validation halves")
    say = log or (lambda _message: None)
    started = time.perf_counter()
    preloaded = preloaded or {}
    if config.backbone_fingerprint is not None:  # before any row trains
        for key, path in preloaded.items():
            meta = read_checkpoint(path)["metadata"]
            label = f"{ROW_BY_KEY[key].label} ({path})"
            check_model_backbone(meta, config.backbone_fingerprint, what=label)
    specs = select_rows(config.rows)
    live = None if pool.uses_ray else say  # a Ray worker's lines come back with its row
    make = functools.partial(
        RowWorker, train, validation, config, workdir, preloaded, trainers, progress, live
    )
    done = {}
    for index, (row, model, lines) in run_tasks(make, list(enumerate(specs, 1)), pool):
        for line in lines:
            say(line)
        done[index] = (row, model)
    rows = [done[i][0] for i in range(len(specs))]
    models = {spec.key: done[i][1] for i, spec in enumerate(specs) if done[i][1] is not None}
    return StudyResult(
        config, rows, len(train), len(validation), time.perf_counter() - started, models
    )


class RowWorker:
    """Loads or trains one row per call, ``(number, spec) -> (row, model or None, lines)``,
    and evaluates it on the validation objects; ``log`` None: its lines are returned."""

    def __init__(self, train, validation, config, workdir, preloaded, trainers, progress, log):
        self.train, self.validation, self.config = train, validation, config
        self.workdir, self.preloaded = Path(workdir), preloaded
        self.trainers, self.progress, self.log = trainers, progress, log
        self.pairs = copresent_pairs(validation)

    def __call__(self, numbered: tuple[int, RowSpec]):
        number, spec = numbered
        lines: list[str] = []
        say = self.log or lines.append
        total, config = len(select_rows(self.config.rows)), self.config
        model, info = None, None
        if spec.key in self.preloaded:
            model, info = load_row_model(spec, self.preloaded[spec.key])  # checked above
            say(f"[{number}/{total}] {spec.label}: loaded {self.preloaded[spec.key]}")
        elif spec.trained:
            say(f"[{number}/{total}] {spec.label}: training {config.train.epochs} epochs")
            checkpoint = self.workdir / f"{spec.key}.pt"
            model, info = train_row(
                spec, self.train, self.validation, config, checkpoint, self.trainers,
                self.progress,
            )  # fmt: skip
            say(f"    {info.seconds:.0f} s, evaluating epoch {info.evaluated_epoch}")
        estimates = method_estimates(spec, model, self.validation, evaluated_gaps(config))
        row = evaluate_estimates(spec, self.validation, estimates, config, self.pairs)
        row.train = info
        return row, model, lines
