"""Fitting the appearance memory (ours, not the paper's) on top of a trained cell.

The cell (H, D, W_proj) is frozen; the memory gate and the gap readout of
:class:`polycepta.appearance.model.Polycepta` are fitted for association itself: for every
frame t, gap k and object present at t and t + k, the object's readout made at t must be more
similar to its own embedding at t + k than any other co-present object's readout is
(softmax cross-entropy over the co-present objects, the appearance-only switch it stands in
for; :func:`polycepta.data.quality.gap_quality` counts the switches). A few dozen parameters
learn from every training object at once, so full-batch steps over whole sequences suffice.

Shapes: T steps (an object's appearances), n objects, d = d_f, P co-present pairs.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from polycepta.appearance.model import Polycepta
from polycepta.data.quality import _flat_index, _frame_groups, gap_quality
from polycepta.data.sequences import ObjectSequence
from polycepta.structures import PolyceptaError
from polycepta.train.config import MemoryFitConfig

# Objects are padded to a common length scene by scene in buckets of at most this many
# (step, object) cells (x 576 floats x 4 bytes: about 75 MB a tensor), so that hundreds of
# short Market-1501 tracklets are not padded to a 500-frame MOT object's length. Only memory
# and speed depend on it, not the fit (the loss is the one-batch loss).
BUCKET_CELLS = 1 << 15


@dataclass
class _Padded:
    """Objects as a padded batch: x (T, n, d) embeddings as the cell sees them (zeros after an
    object's end); at (E, 2) (step, object) of each flat row (the order of
    :func:`polycepta.data.quality.raw_estimates`); context (T, n, c) the context gate's
    features of each appearance (None: the gate reads none)."""

    x: torch.Tensor
    at: torch.Tensor
    context: torch.Tensor | None = None

    def flat(self, values: torch.Tensor) -> torch.Tensor:
        """(T, n, ...) -> (E, ...) in flat rows."""
        return values[self.at[:, 0], self.at[:, 1]]


def _pad(objects: list[ObjectSequence], contexts: dict | None = None) -> _Padded:
    """``contexts``: {(scene, track_id): (L, c) gate features} of the objects, or None."""
    steps = max(len(o.frames) for o in objects)
    x = np.zeros((steps, len(objects), objects[0].embeddings.shape[1]), np.float32)
    at = []
    for i, o in enumerate(objects):
        x[: len(o.frames), i] = o.embeddings
        at.extend((j, i) for j in range(len(o.frames)))
    context = None
    if contexts is not None:
        width = next(iter(contexts.values())).shape[1]
        padded = np.zeros((steps, len(objects), width), np.float32)
        for i, o in enumerate(objects):
            padded[: len(o.frames), i] = contexts[o.scene, o.track_id]
        context = torch.from_numpy(padded)
    return _Padded(torch.from_numpy(x), torch.tensor(at), context)


def copresent_pairs(objects: list[ObjectSequence], gap: int) -> tuple[torch.Tensor, ...]:
    """Every (estimate row at t, truth row at t + gap) of objects present at both, with the
    truth's column id and whether the pair is the same object: four (P,) tensors, and the
    number of columns. Columns with a single candidate are left out (nothing to confuse)."""
    _, frame, obj = _flat_index(objects)
    row_of = {key: r for r, key in enumerate(zip(obj.tolist(), frame.tolist(), strict=True))}
    est, truth, column, same = [], [], [], []
    for rows in _frame_groups(objects):
        later = np.array(
            [row_of.get((o, f + gap), -1) for o, f in zip(obj[rows], frame[rows], strict=True)]
        )
        rows, later = rows[later >= 0], later[later >= 0]
        if len(rows) < 2:
            continue
        first = len(set(column))
        for c, target in enumerate(later):
            est.extend(rows.tolist())
            truth.extend([int(target)] * len(rows))
            column.extend([first + c] * len(rows))
            same.extend((np.arange(len(rows)) == c).tolist())
    tensors = [torch.tensor(v, dtype=torch.long) for v in (est, truth, column)]
    return (*tensors, torch.tensor(same, dtype=torch.bool), len(set(column)))


def _frozen_cell(model: Polycepta, padded: _Padded) -> tuple[torch.Tensor, torch.Tensor]:
    """The frozen cell's estimates and states over the padded objects, (T, n, d), (T, n, w)."""
    with torch.no_grad():
        return model.forward_sequence(padded.x)


def _memories(
    model: Polycepta, padded: _Padded, cell: tuple | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """The frozen cell's estimates and the memory recursion: (x_hat (E, d), M (E, d)) in flat
    rows; differentiable in the memory's parameters only. ``cell``: :func:`_frozen_cell`'s
    outputs, computed once by the caller (the cell does not change during a fit)."""
    x_hat, states = cell if cell is not None else _frozen_cell(model, padded)
    h = states[..., : model.d_state]
    memory = padded.x.new_zeros(padded.x.shape[1:])
    memories = []
    alive = padded.x.abs().sum(-1, keepdim=True) > 0  # (T, n, 1); False after an end
    for t in range(padded.x.shape[0]):
        # After an object's end its memory is held, not updated with the zero padding: a gate
        # of 1 would empty it, and the norm of an empty memory has no gradient (NaN).
        context = None if padded.context is None else padded.context[t]
        new, _ = model.remember(padded.x[t], h[t], memory, context)
        memory = torch.where(alive[t], new, memory)
        memories.append(memory)
    return padded.flat(x_hat), padded.flat(torch.stack(memories))


def _association_loss(readout, truth, pairs, tau: float) -> torch.Tensor:
    """Cross-entropy of each truth column over the co-present readouts, summed over the
    columns (the caller divides by the number of columns of all buckets)."""
    est, target, column, same, columns = pairs
    if columns == 0:
        return readout.new_zeros(())
    logits = (F.normalize(readout[est], dim=-1) * truth[target]).sum(-1) / tau  # (P,)
    top = torch.full((columns,), -torch.inf).scatter_reduce(0, column, logits.detach(), "amax")
    total = torch.zeros(columns).index_add(0, column, torch.exp(logits - top[column]))
    positive = torch.zeros(columns).index_add(0, column, logits * same.to(logits.dtype))
    return (torch.log(total) + top - positive).sum()


def buckets(objects: list[ObjectSequence], cells: int) -> list[list[ObjectSequence]]:
    """``objects`` cut into groups of whole scenes (pairs never cross a scene), scenes in
    order of their longest object, each group padded to at most ``cells`` (step, object)
    cells unless one scene alone is larger."""
    by_scene: dict[str, list[ObjectSequence]] = {}
    for o in objects:
        by_scene.setdefault(o.scene, []).append(o)
    scenes = sorted(by_scene.values(), key=lambda group: max(len(o) for o in group))
    out: list[list[ObjectSequence]] = []
    for group in scenes:  # sorted: a group's longest object is the bucket's longest so far
        longest = max(len(o) for o in group)
        if out and longest * (len(out[-1]) + len(group)) <= cells:
            out[-1].extend(group)
        else:
            out.append(list(group))
    return out


@dataclass
class _Bucket:
    """One bucket's padded objects, unit truth rows (E, d), co-present pairs per gap, and the
    frozen cell's outputs over them (computed at the first step)."""

    padded: _Padded
    truth: torch.Tensor
    pairs: dict
    cell: tuple | None = None

    @classmethod
    def of(cls, objects: list[ObjectSequence], gaps, contexts=None, targets=None) -> _Bucket:
        """``targets``: {(scene, track_id): (L,) bool} the appearances a readout must pick
        its object out at (None: all)."""
        padded = _pad(objects, contexts)
        truth = F.normalize(padded.flat(padded.x), dim=-1)
        pairs = {k: copresent_pairs(objects, k) for k in gaps}
        if targets is not None:
            ok = torch.from_numpy(np.concatenate([targets[o.scene, o.track_id] for o in objects]))
            pairs = {k: _only_targets(p, ok) for k, p in pairs.items()}
        return cls(padded, truth, pairs)


def _only_targets(pairs: tuple, ok: torch.Tensor) -> tuple:
    """The co-present pairs whose truth row ``ok`` (E,) allows, columns numbered again."""
    est, target, column, same, _ = pairs
    keep = ok[target]
    if not keep.any():
        return est[:0], target[:0], column[:0], same[:0], 0
    kept, column = torch.unique(column[keep], return_inverse=True)
    return est[keep], target[keep], column, same[keep], len(kept)


def _fit_step(
    model: Polycepta, parts: list[_Bucket], gaps, tau: float, read: str = "readout"
) -> float:
    """Backpropagate the mean over gaps of the mean cross-entropy over every bucket's columns
    at that gap (gaps no bucket has a pair for are left out), bucket by bucket so that only
    one bucket's graph is held at a time; returns the loss. ``read``: what a track expects
    after the gap, the readout or the memory alone (the tracker's default read)."""
    columns = {k: sum(part.pairs[k][4] for part in parts) for k in gaps}
    weight = {
        k: 1.0 / (columns[k] * sum(c > 0 for c in columns.values())) for k in gaps if columns[k]
    }
    total = 0.0
    for part in parts:
        if part.cell is None:
            part.cell = _frozen_cell(model, part.padded)
        x_hat, memory = _memories(model, part.padded, part.cell)
        loss = sum(
            _association_loss(
                memory
                if read == "memory"
                else model.read_memory(x_hat, memory, torch.tensor(float(k))),
                part.truth,
                part.pairs[k],
                tau,
            )
            * w
            for k, w in weight.items()
        )
        loss.backward()
        total += float(loss.detach())
    return total


def fit_memory(
    model: Polycepta,
    objects: list[ObjectSequence],
    config: MemoryFitConfig,
    progress=True,
    bucket_cells: int = BUCKET_CELLS,
    contexts: dict | None = None,
    read: str = "readout",
    targets: dict | None = None,
) -> list[float]:
    """Fit the memory gate and readout of ``model`` (a memory cell) in place on ``objects``;
    the rest of the cell is frozen (``bucket_cells``: see :data:`BUCKET_CELLS`). A context
    gate needs ``contexts`` ({(scene, track_id): (L, c) gate features}); ``read``: what the
    association loss compares, the readout for the gap or the memory alone; ``targets``: which
    later appearances it is compared with (:meth:`_Bucket.of`). Returns the loss of every
    step."""
    if not model.use_memory:
        raise PolyceptaError("fit_memory needs a cell with memory='gated'")
    if not objects:
        raise PolyceptaError("fit_memory needs training objects")
    if model.gate_from_context and contexts is None:
        raise PolyceptaError("fit_memory: a context gate needs the objects' contexts")
    groups = buckets(objects, bucket_cells)
    parts = [_Bucket.of(group, config.gaps, contexts, targets) for group in groups]
    if not any(part.pairs[k][4] for part in parts for k in config.gaps):
        raise PolyceptaError("fit_memory: no co-present objects at any gap of the fit")
    params = model.memory_parameters()
    frozen = [p for p in model.parameters() if all(p is not q for q in params)]
    saved = [p.requires_grad for p in frozen]
    for p in frozen:
        p.requires_grad_(False)
    for p in params:
        p.requires_grad_(True)
    optimizer = torch.optim.Adam(params, lr=config.lr)
    losses = []
    try:
        for _ in tqdm(range(config.steps), desc="memory fit", unit="step", disable=not progress):
            optimizer.zero_grad()
            losses.append(_fit_step(model, parts, config.gaps, config.tau, read))
            optimizer.step()
    finally:
        for p, flag in zip(frozen, saved, strict=True):
            p.requires_grad_(flag)
    model.eval()
    return losses


def memory_readouts(
    model: Polycepta,
    objects: list[ObjectSequence],
    gaps: tuple[int, ...],
    contexts: dict | None = None,
    read: str = "readout",
) -> dict[int, np.ndarray]:
    """What a tracker expects of each object ``k`` frames after each appearance, for every
    gap k of ``gaps``: {k: (E, d)}; the readout for the memory cell (the recursion runs once
    for all gaps; ``read="memory"``: the memory alone, for every gap; ``contexts`` as for
    :func:`fit_memory`), the step's estimate for the paper's cell."""
    padded = _pad(objects, contexts if model.gate_from_context else None)
    with torch.no_grad():
        if not model.use_memory:
            x_hat = padded.flat(model.forward_sequence(padded.x)[0]).numpy()
            return dict.fromkeys(gaps, x_hat)
        x_hat, memory = _memories(model, padded)
        if read == "memory":
            return dict.fromkeys(gaps, memory.numpy())
        return {
            gap: model.read_memory(x_hat, memory, torch.tensor(float(gap))).numpy() for gap in gaps
        }


def memory_estimates(model: Polycepta, objects: list[ObjectSequence], gap: int) -> np.ndarray:
    """:func:`memory_readouts` for one gap, (E, d_f)."""
    return memory_readouts(model, objects, (gap,))[gap]


def memory_report(
    model: Polycepta, objects: list[ObjectSequence], gaps, contexts=None, read="readout"
) -> dict:
    """Mean similarity, margin, switches and pairs per gap (keyed "gap{k}", as
    :func:`polycepta.data.quality.quality_report`) of the estimate made for that gap
    (``contexts``, ``read``: as for :func:`memory_readouts`)."""
    readouts = memory_readouts(model, objects, tuple(gaps), contexts, read)
    return {f"gap{k}": gap_quality(objects, est, k).summary() for k, est in readouts.items()}


def add_memory_to_checkpoint(
    path: Path,
    train_objects: list[ObjectSequence],
    val_objects: list[ObjectSequence],
    config: MemoryFitConfig,
    progress: bool = True,
    provenance: dict | None = None,
) -> dict:
    """Give the trained paper cell in ``path`` a memory fitted on ``train_objects`` and write
    it back (the memory cell; its metadata gains ``memory_fit``, with ``provenance`` (where
    the objects came from) in it, and, with validation objects, ``validation_readout`` /
    ``validation_paper`` per gap). Returns the readout's report."""
    from polycepta.appearance.cells import with_memory, without_memory
    from polycepta.appearance.checkpoint import load_polycepta, save_checkpoint

    trained, metadata = load_polycepta(path)
    cell = with_memory(without_memory(trained) if trained.use_memory else trained)
    losses = fit_memory(cell, train_objects, config, progress)
    fit = {**asdict(config), "first_loss": losses[:1], "last_loss": losses[-1:]}
    metadata = {**metadata, "memory_fit": {**fit, "objects": len(train_objects),
                                           **(provenance or {})}}  # fmt: skip
    report = {}
    if val_objects:
        gaps = tuple(sorted({1, *config.gaps}))
        report = memory_report(cell, val_objects, gaps)
        metadata["validation_readout"] = report
        metadata["validation_paper"] = memory_report(without_memory(cell), val_objects, gaps)
    save_checkpoint(path, cell, **metadata)
    return report
