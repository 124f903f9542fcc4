"""Cross-category generalisation on held-out halves (paper: Cross-Category Generalization
Evaluation, and the seen/unseen state-erasure table).

Polycepta is trained on the training halves of one MOTChallenge class A and evaluated on the
validation halves of A (seen) and of another class B (unseen), beside the raw embedding on
each. The model selection sees A's validation halves only, never B. When B has training
objects of its own, the full model is also trained on B: the in-class reference that the
paper measures the transfer gap against.

MOTChallenge marks every class but pedestrians "not to be considered" (consider = 0), so a
non-pedestrian class is taken with ``consider_only=False``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from polycepta.data.sequences import PEDESTRIAN, ObjectFilter, ObjectSequence, half_split
from polycepta.embedding.embedder import Embedder
from polycepta.io.mot import load_sequence
from polycepta.structures import PolyceptaError
from polycepta.study.rows import ROW_BY_KEY
from polycepta.study.table import (
    RowResult,
    StudyConfig,
    Trainers,
    TrainInfo,
    evaluate_estimates,
    evaluated_gaps,
    method_estimates,
    train_row,
)
from polycepta.train.dataset import DataConfig, load_training_data, sequence_folders

# MOT16/17 ground-truth class ids (MOT15 files have no class column: all pedestrians).
CLASS_NAMES = {
    1: "pedestrian",
    2: "person on vehicle",
    3: "car",
    4: "bicycle",
    5: "motorbike",
    6: "non-motorized vehicle",
    7: "static person",
    8: "distractor",
    9: "occluder",
    10: "occluder on the ground",
    11: "occluder full",
    12: "reflection",
}
PARTS = ("train", "validation")


def class_name(cls: int) -> str:
    return f"{cls} ({CLASS_NAMES.get(cls, 'unknown class')})"


@dataclass(frozen=True)
class CrossCategoryConfig:
    """train_class A, test_class B: MOTChallenge class ids.

    min_objects: the fewest objects a half must hold to be used (A's training halves, A's and
        B's validation halves): below ten, P10 and switch counts rest on a handful of tracks.
    rows: models trained on A (paper: with and without state erasure).
    reference: also train the full model on B, when B has ``min_objects`` training objects.
    """

    train_class: int
    test_class: int
    min_objects: int = 10
    rows: tuple[str, ...] = ("full", "no_erasure")
    reference: bool = True

    def __post_init__(self) -> None:
        if self.train_class == self.test_class:
            raise PolyceptaError("--cross-category needs two different classes")


@dataclass
class CategoryData:
    """One class's objects in the training and validation halves."""

    cls: int
    train: list[ObjectSequence]
    validation: list[ObjectSequence]


@dataclass
class CrossEntry:
    trained_on: int | None  # None: a free baseline
    tested_on: int
    row: RowResult


@dataclass
class CrossResult:
    config: CrossCategoryConfig
    counts: dict[int, dict[str, int]]
    entries: list[CrossEntry]
    notes: list[str]


def category_filter(cls: int, base: ObjectFilter | None = None) -> ObjectFilter:
    """``base`` (default ObjectFilter()) restricted to one class; the consider flag only
    counts for pedestrians."""
    base = base or ObjectFilter()
    return replace(base, classes=(cls,), consider_only=base.consider_only and cls == PEDESTRIAN)


def class_counts(
    paths: list[str | Path], base: ObjectFilter | None = None
) -> dict[int, dict[str, int]]:
    """Objects per class in the training and validation halves of every sequence with images,
    counted on the ground truth as ``object_sequences`` keeps them (visibility, consider
    flag per :func:`category_filter`, ``min_length``); crops are not checked."""
    base = base or ObjectFilter()
    counts: dict[int, dict[str, int]] = {}
    for folder in sequence_folders(paths):
        seq = load_sequence(folder, with_det=False)
        if seq.info.image_dir is None or seq.gt is None:
            continue  # training skips it too
        gt = seq.gt
        considered = (gt.score > 0) | (gt.cls != PEDESTRIAN) | (not base.consider_only)
        visible = (gt.visibility >= base.min_visibility) & considered
        for part, (first, last) in zip(PARTS, half_split(seq.info.length), strict=True):
            keep = visible & (gt.frame >= first) & (gt.frame <= last)
            pairs, length = np.unique(
                np.stack([gt.cls[keep], gt.track_id[keep]], axis=1), axis=0, return_counts=True
            )
            long_enough = pairs[length >= base.min_length]
            classes, per_class = np.unique(long_enough[:, 0], return_counts=True)
            for cls, n in zip(classes.tolist(), per_class.tolist(), strict=True):
                entry = counts.setdefault(int(cls), dict.fromkeys(PARTS, 0))
                entry[part] += int(n)
    return dict(sorted(counts.items()))


def counts_table(counts: dict[int, dict[str, int]]) -> str:
    lines = [f"  {'class':<28} {'train':>6} {'val':>6}"]
    for cls, n in counts.items():
        lines.append(f"  {class_name(cls):<28} {n['train']:>6} {n['validation']:>6}")
    return "\n".join(lines)


def check_support(counts: dict[int, dict[str, int]], cross: CrossCategoryConfig) -> None:
    """Raise a PolyceptaError, with the counts of every class, unless the data supports it."""
    a, b, need = cross.train_class, cross.test_class, cross.min_objects
    missing = []
    have = {c: counts.get(c, dict.fromkeys(PARTS, 0)) for c in (a, b)}
    if have[a]["train"] < need:
        missing.append(f"class {class_name(a)} has {have[a]['train']} training objects")
    for c in (a, b):
        if have[c]["validation"] < need:
            missing.append(f"class {class_name(c)} has {have[c]['validation']} held-out objects")
    if have[b]["train"] == 0:
        missing.append(f"class {class_name(b)} has no object in the training halves")
    if missing:
        usable = [str(c) for c, n in counts.items() if min(n["train"], n["validation"]) >= need]
        raise PolyceptaError(
            f"the data cannot support --cross-category {a} {b}: "
            + "; ".join(missing)
            + f" (at least {need} needed). Objects per class in these sequences "
            f"(training / validation halves):\n{counts_table(counts)}\n"
            f"classes with enough objects in both halves: {', '.join(usable) or 'none'}"
        )


def load_category(
    paths: list[str | Path],
    embedder: Embedder,
    cls: int,
    base: ObjectFilter | None = None,
    cache_dir: Path | None = None,
    progress: bool = True,
) -> CategoryData:
    """One class's objects in both halves, through the embedding cache."""
    config = DataConfig(split="half", object_filter=category_filter(cls, base), cache_dir=cache_dir)
    data = load_training_data(paths, embedder, config, progress=progress)
    return CategoryData(cls, data.train, data.validation)


def run_cross_category(
    a: CategoryData,
    b: CategoryData,
    study: StudyConfig,
    cross: CrossCategoryConfig,
    counts: dict[int, dict[str, int]],
    workdir: Path,
    *,
    reuse: dict[str, tuple[torch.nn.Module, TrainInfo | None]] | None = None,
    trainers: Trainers | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> CrossResult:
    """Train on A (or ``reuse`` (model, how it was trained) already trained on exactly A's
    training objects with ``study``), and evaluate on the held-out objects of A and B."""
    say = log or (lambda _message: None)
    trainers = trainers or Trainers()
    reuse = reuse or {}
    models: list[tuple[str, int, torch.nn.Module, TrainInfo | None]] = []
    notes: list[str] = []
    for key in cross.rows:
        spec = ROW_BY_KEY[key]
        if key in reuse:
            say(f"cross-category: {spec.label} trained on {class_name(a.cls)}: reused")
            models.append((key, a.cls, *reuse[key]))
            continue
        say(f"cross-category: training {spec.label} on class {class_name(a.cls)}")
        path = Path(workdir) / f"{key}_class{a.cls}.pt"
        model, info = train_row(spec, a.train, a.validation, study, path, trainers, progress)
        models.append((key, a.cls, model, info))
    if cross.reference and len(b.train) >= cross.min_objects:
        say(f"cross-category: training the in-class reference on class {class_name(b.cls)}")
        path = Path(workdir) / f"full_class{b.cls}.pt"
        try:
            model, info = train_row(
                ROW_BY_KEY["full"], b.train, b.validation, study, path, trainers, progress
            )
            models.append(("full", b.cls, model, info))
        except PolyceptaError as exc:  # e.g. no frame with two co-present objects of B
            notes.append(f"no in-class reference for class {class_name(b.cls)}: {exc}")
    elif cross.reference:
        notes.append(
            f"no in-class reference: class {class_name(b.cls)} has {len(b.train)} training "
            f"objects (< {cross.min_objects})"
        )
    entries = []
    for test in (a, b):
        entries.append(CrossEntry(None, test.cls, _evaluate("raw", None, None, test, study)))
        for key, trained_on, model, info in models:
            row = _evaluate(key, model, info, test, study)
            entries.append(CrossEntry(trained_on, test.cls, row))
    return CrossResult(cross, counts, entries, notes)


def _evaluate(key: str, model, info, test: CategoryData, study: StudyConfig) -> RowResult:
    spec = ROW_BY_KEY[key]
    row = evaluate_estimates(
        spec,
        test.validation,
        method_estimates(spec, model, test.validation, evaluated_gaps(study)),
        study,
    )
    row.train = info
    return row


def transfer_gaps(result: CrossResult) -> dict[int, dict[str, float]]:
    """Per gap, on the unseen class B: the full model's margin and switch rate trained on B
    (reference, when there is one) and trained on A; ``margin_drop`` = reference - transfer."""
    a, b = result.config.train_class, result.config.test_class
    by = {(e.row.key, e.trained_on, e.tested_on): e.row for e in result.entries}
    out = {}
    transfer = by.get(("full", a, b))
    reference = by.get(("full", b, b))
    if transfer is None:
        return out
    for gap, metrics in transfer.gaps.items():
        if metrics.pairs == 0:  # B's halves are too short for this gap
            continue
        ref = reference.gaps[gap] if reference is not None else None
        out[gap] = {
            "transfer_margin": metrics.margin,
            "transfer_switch_rate": metrics.switch_rate,
            "reference_margin": ref.margin if ref else float("nan"),
            "reference_switch_rate": ref.switch_rate if ref else float("nan"),
            "margin_drop": (ref.margin - metrics.margin) if ref else float("nan"),
        }
    return out
