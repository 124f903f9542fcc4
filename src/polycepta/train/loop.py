"""Training Polycepta as the paper does (Learning Strategy), with validation every epoch
against the free baselines (the raw embedding and its moving average), keeping the best model.

Appearance states live in one table with a row per training object. Each step reads the rows of
the batch's objects, advances them one step and writes them back (out of place, so gradients
flow through time); every ``window`` steps the loss is back-propagated and the table detached
(truncated back-propagation through time). State-Erasure Learning zeroes the table at the start
of every epoch.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from polycepta.appearance.model import Polycepta
from polycepta.data.quality import (
    ema_estimates,
    quality_report,
    raw_estimates,
    recurrent_estimates,
)
from polycepta.data.sequences import ObjectSequence
from polycepta.structures import PolyceptaError
from polycepta.train import distributed
from polycepta.train.config import TrainConfig
from polycepta.train.finetune import BackboneTraining, with_embeddings
from polycepta.train.losses import (
    LossBalancer,
    contrastive_loss,
    orthogonality_loss,
    prediction_loss,
)
from polycepta.train.run_files import (
    EpochLog,
    plot_losses,
    read_resume_state,
    save_best,
    save_resume_state,
)
from polycepta.train.sampler import make_sampler

__all__ = ["EpochLog", "TrainConfig", "train_polycepta", "validate"]


def selection_score(report: dict, gaps: tuple[int, ...], select_by: str) -> float:
    """Higher is better: minus the switches (plus the mean margin as a tie-break below one
    switch), or the mean margin."""
    margin = float(np.nanmean([report[f"gap{g}"]["margin"] for g in gaps]))
    if select_by == "margin":
        return margin
    switches = sum(report[f"gap{g}"]["switches"] for g in gaps)
    return -float(switches) + 0.5 * float(np.tanh(margin))


def keeps_epoch(score: float, best: float, validated: bool) -> bool:
    """Whether an epoch scoring ``score`` replaces the kept one (best so far ``best``):
    without a usable validation score (no split, or no co-present pair: NaN) there is
    nothing to select by, so the last epoch is kept."""
    return not validated or math.isnan(score) or score > best


def validate(
    model: Polycepta, objects: list[ObjectSequence], gaps: tuple[int, ...], select_by: str
) -> tuple[dict, float]:
    """Mean similarity, margin and appearance-only switches per gap, and the selection score."""
    model.eval()
    estimates, _ = recurrent_estimates(model.step, objects, model.config.state_width)
    report = quality_report(objects, estimates, gaps)
    return report, selection_score(report, gaps, select_by)


def baseline_validation(objects: list[ObjectSequence], gaps: tuple[int, ...]) -> dict:
    """The same figures for the raw embedding of frame t and its moving average."""
    return {
        name: quality_report(objects, est, gaps)
        for name, est in (("raw", raw_estimates(objects)), ("ema", ema_estimates(objects)))
    }


def train_polycepta(
    model: Polycepta,
    train_objects: list[ObjectSequence],
    val_objects: list[ObjectSequence],
    config: TrainConfig,
    out: Path,
    metadata: dict | None = None,
    resume: bool = False,
    progress: bool = True,
    backbone: BackboneTraining | None = None,
) -> list[EpochLog]:
    """Train in place; writes ``out`` (best on validation), ``out.last.pt`` (to resume),
    ``out.log.jsonl`` (one line per epoch) and ``out.loss.png``. Returns the epoch logs.

    With ``backbone``, its trainable blocks learn too, from crops (see :mod:`finetune`); the
    checkpoint then also carries those blocks and the trained backbone's fingerprint.
    """
    out = Path(out)
    world = distributed.World.current()
    if backbone is not None and world.size > 1:
        raise PolyceptaError(
            "training the backbone under torchrun is not supported: run it in one process"
        )
    torch.manual_seed(config.seed)
    # The cell is a few dozen small operators per step: one intra-op thread is ~15x faster
    # than two on a 2-core machine (thread hand-off costs more than the arithmetic).
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _train(
            model,
            train_objects,
            val_objects,
            config,
            out,
            metadata,
            resume,
            progress,
            world,
            backbone,
        )
    finally:
        torch.set_num_threads(threads)


def _validation(model, val_objects, config, backbone):
    """(validation report, score, the trained backbone's raw-embedding report or {})."""
    if not val_objects:
        return {}, 0.0, {}
    if backbone is None:
        return (*validate(model, val_objects, config.validation_gaps, config.select_by), {})
    backbone.trainable.eval()
    objects = with_embeddings(val_objects, backbone.trainable.embed(backbone.val_inputs))
    report, score = validate(model, objects, config.validation_gaps, config.select_by)
    return report, score, quality_report(objects, raw_estimates(objects), config.validation_gaps)


def _encode(batch, backbone) -> tuple[torch.Tensor, torch.Tensor]:
    """X_t and the targets of one step, (n, d_f) each: cached, or from the trained backbone."""
    if backbone is None:
        return torch.from_numpy(batch.x), torch.from_numpy(batch.target)
    rows = np.concatenate([batch.x_rows, batch.target_rows])
    embeddings = backbone.trainable(backbone.train_inputs[rows])  # (2n, d_f)
    return embeddings[: len(batch.x_rows)], embeddings[len(batch.x_rows) :]


@dataclass
class _Run:
    """What one training run carries from epoch to epoch; the resume checkpoint saves it."""

    balancer: LossBalancer
    states: torch.Tensor
    history: list[EpochLog] = field(default_factory=list)
    step_losses: list[float] = field(default_factory=list)
    best_score: float = -math.inf
    start_epoch: int = 1


@dataclass(frozen=True)
class _Setup:
    """What stays fixed through a run's epochs: the cell (and its DDP wrapper), the sampler,
    the optimiser and its parameter list, the recipe, the process world and the backbone."""

    model: Polycepta
    ddp_model: torch.nn.Module
    sampler: object
    optimizer: torch.optim.Optimizer
    trainable: list
    config: TrainConfig
    world: distributed.World
    backbone: BackboneTraining | None
    progress: bool


def _train(
    model, train_objects, val_objects, config, out, metadata, resume, progress, world, backbone
):
    last_path = out.with_suffix(".last.pt")
    log_path = out.with_suffix(".log.jsonl")
    sampler = make_sampler(config.sampler, train_objects, config.batch_size, config.max_gap)
    optimizer, trainable = _make_optimizer(model, config, backbone)
    ddp_model = world.wrap(model)
    run = _Run(LossBalancer(), torch.zeros(len(sampler), model.config.state_width))
    if resume and last_path.is_file():
        _resume(run, last_path, log_path, model, optimizer, backbone, world, config)
    baselines = baseline_validation(val_objects, config.validation_gaps) if val_objects else {}
    if run.start_epoch == 1:
        _epoch_zero(run, model, val_objects, config, out, metadata, baselines, backbone, world)

    setup = _Setup(
        model, ddp_model, sampler, optimizer, trainable, config, world, backbone, progress
    )
    for epoch in range(run.start_epoch, config.epochs + 1):
        started = time.perf_counter()
        steps, sums = _train_epoch(run, setup, epoch)
        val, score, backbone_raw = _validation(model, val_objects, config, backbone)
        entry = EpochLog(
            epoch,
            steps,
            sums[0] / steps,
            sums[1] / steps,
            time.perf_counter() - started,
            val,
            score,
            backbone_raw,
        )
        run.history.append(entry)
        if world.is_main:
            if keeps_epoch(score, run.best_score, bool(val_objects)):
                run.best_score = run.best_score if math.isnan(score) else score
                save_best(out, model, config, metadata, run.history, baselines, backbone)
            with log_path.open("a") as handle:
                handle.write(json.dumps(dataclasses.asdict(entry)) + "\n")
            save_resume_state(last_path, run, epoch, model, optimizer, backbone, config)
            plot_losses(out.with_suffix(".loss.png"), run.step_losses, run.history)
    return run.history


def _make_optimizer(model, config, backbone):
    """AdamW over the cell (and the backbone's trainable blocks, at their own rate), and the
    flat list of its parameters for gradient clipping."""
    for p in model.memory_parameters():  # the memory is fitted afterwards (memory_fit)
        p.requires_grad_(False)
    groups = [{"params": [p for p in model.parameters() if p.requires_grad], "lr": config.lr}]
    if backbone is not None:
        trained = [p for p in backbone.trainable.parameters() if p.requires_grad]
        groups.append({"params": trained, "lr": backbone.lr})
    optimizer = torch.optim.AdamW(groups, lr=config.lr, weight_decay=config.weight_decay)
    return optimizer, [p for group in groups for p in group["params"]]


def _resume(run: _Run, last_path, log_path, model, optimizer, backbone, world, config) -> None:
    saved = read_resume_state(last_path, model, optimizer, run.states.shape, backbone, config)
    run.balancer = LossBalancer(**saved["balancer"])
    run.states = saved["states"]
    run.history = [EpochLog(**e) for e in saved["history"]]
    run.step_losses = saved["step_losses"]
    run.best_score = saved["best_score"]
    run.start_epoch = saved["epoch"] + 1
    torch.set_rng_state(saved["torch_rng"])
    if world.is_main:
        # A kill after an epoch's log line but before its checkpoint would repeat that epoch
        # in the log: rewrite it from the checkpoint, whose history is the truth.
        log_path.write_text("".join(json.dumps(dataclasses.asdict(e)) + "\n" for e in run.history))


def _epoch_zero(run: _Run, model, val_objects, config, out, metadata, baselines, backbone, world):
    # Epoch 0 is the untrained, identity-initialised cell: X_hat = X_t, the raw embedding.
    val, score, backbone_raw = _validation(model, val_objects, config, backbone)
    run.history.append(EpochLog(0, 0, float("nan"), float("nan"), 0.0, val, score, backbone_raw))
    run.best_score = -math.inf if math.isnan(score) else score
    if world.is_main:
        save_best(out, model, config, metadata, run.history, baselines, backbone)
        out.with_suffix(".log.jsonl").write_text(
            json.dumps(dataclasses.asdict(run.history[0])) + "\n"
        )


def _train_epoch(run: _Run, setup: _Setup, epoch: int) -> tuple[int, np.ndarray]:
    """One pass over the sampler, updating ``run.states`` and ``run.step_losses``; returns the
    step count and the summed (L_f, L_orth)."""
    config, world, backbone = setup.config, setup.world, setup.backbone
    trainable, optimizer = setup.trainable, setup.optimizer
    rng = np.random.default_rng([config.seed, epoch])
    if config.state_erasure:
        run.states = torch.zeros_like(run.states)  # State-Erasure Learning: H_0 = 0 every epoch
    setup.model.train()
    if backbone is not None:
        backbone.trainable.train()
    sums = np.zeros(2)
    steps, window_loss, in_window = 0, 0.0, 0
    bar = tqdm(
        world.shard(setup.sampler.epoch(rng)),
        desc=f"epoch {epoch}/{config.epochs}",
        unit="step",
        disable=not (setup.progress and world.is_main),
        leave=False,
    )
    for batch, whole in bar:
        loss_f, loss_o, loss_p = _step_losses(run, setup, batch, whole)
        window_loss = window_loss + run.balancer(loss_f, loss_o, loss_p, config.prediction_weight)
        sums += [loss_f.item(), loss_o.item() if loss_o is not None else 0.0]
        steps += 1
        in_window += 1
        if in_window == config.window:
            _optimise(trainable, optimizer, window_loss / in_window, config.grad_clip)
            run.step_losses.append(window_loss.item() / in_window)
            run.states = run.states.detach()
            window_loss, in_window = 0.0, 0
    if in_window:
        _optimise(trainable, optimizer, window_loss / in_window, config.grad_clip)
        run.step_losses.append(window_loss.item() / in_window)
    run.states = run.states.detach()
    if steps == 0:
        raise PolyceptaError("an epoch produced no batch: too few co-present training objects")
    return steps, sums


def _step_losses(run: _Run, setup: _Setup, batch, whole):
    """Advance the batch's states one step (written back into ``run.states``) and return
    (L_f, L_orth or None, L_pred or None) over the whole gathered batch."""
    config = setup.config
    local_idx = torch.from_numpy(batch.object_index)
    x, target = _encode(batch, setup.backbone)
    x_hat, h = setup.ddp_model(x, run.states[local_idx])
    x_hat_all, h_all, target_all = setup.world.gather(x_hat, h, target)
    run.states = run.states.index_copy(0, torch.from_numpy(whole.object_index), h_all)
    loss_f = contrastive_loss(x_hat_all, target_all, config.tau_f, config.symmetric_loss)
    h_only = h_all[:, : setup.model.config.d_state]  # L_orth is over H, not the memory
    loss_o = orthogonality_loss(h_only, config.tau_h) if config.use_orthogonality else None
    loss_p = prediction_loss(x_hat_all, target_all) if config.prediction_weight > 0 else None
    return loss_f, loss_o, loss_p


def _optimise(parameters, optimizer, loss, grad_clip: float) -> None:
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(parameters, grad_clip)
    optimizer.step()
