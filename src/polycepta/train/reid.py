"""Training the frame-wise ReID baseline with L_f on consecutive appearances, for the same
epochs and batches as Polycepta (paper: Qualitative Appearance-State Evolution)."""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from polycepta.appearance.checkpoint import save_checkpoint
from polycepta.appearance.reid import ReidHead
from polycepta.data.quality import quality_report, raw_estimates
from polycepta.data.sequences import ObjectSequence
from polycepta.train.loop import EpochLog, TrainConfig, keeps_epoch, selection_score
from polycepta.train.losses import contrastive_loss
from polycepta.train.sampler import make_sampler


def reid_validation(
    model: ReidHead, objects: list[ObjectSequence], gaps: tuple[int, ...], select_by: str
) -> tuple[dict, float]:
    if not objects:  # no validation split: nothing to select by
        return {}, 0.0
    with torch.no_grad():
        emb = model.eval()(torch.from_numpy(raw_estimates(objects))).numpy()
    report = quality_report(objects, emb, gaps, targets=emb)
    return report, selection_score(report, gaps, select_by)


def train_reid(
    model: ReidHead,
    train_objects: list[ObjectSequence],
    val_objects: list[ObjectSequence],
    config: TrainConfig,
    out: Path,
    metadata: dict | None = None,
    progress: bool = True,
) -> list[EpochLog]:
    """Train in place; writes the best-on-validation head to ``out`` and ``out.log.jsonl``."""
    out = Path(out)
    torch.manual_seed(config.seed)
    sampler = make_sampler(config.sampler, train_objects, config.batch_size, config.max_gap)
    optimizer = torch.optim.AdamW(
        model.parameters(), lr=config.lr, weight_decay=config.weight_decay
    )

    def save_best(epoch: int, val: dict) -> None:
        save_checkpoint(
            out,
            model,
            kind="reid",
            train_config=dataclasses.asdict(config),
            best_epoch=epoch,
            validation=val,
            **(metadata or {}),
        )

    val, score = reid_validation(model, val_objects, config.validation_gaps, config.select_by)
    history = [EpochLog(0, 0, float("nan"), 0.0, 0.0, val, score)]
    best = -math.inf if math.isnan(score) else score
    save_best(0, val)
    for epoch in range(1, config.epochs + 1):
        rng = np.random.default_rng([config.seed, epoch])
        model.train()
        started, total, steps = time.perf_counter(), 0.0, 0
        for batch in tqdm(
            sampler.epoch(rng), desc=f"reid epoch {epoch}", disable=not progress, leave=False
        ):
            loss = contrastive_loss(
                model(torch.from_numpy(batch.x)),
                model(torch.from_numpy(batch.target)),
                config.tau_f,
                symmetric=config.symmetric_loss,
            )
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            optimizer.step()
            total += loss.item()
            steps += 1
        val, score = reid_validation(model, val_objects, config.validation_gaps, config.select_by)
        history.append(
            EpochLog(
                epoch, steps, total / max(steps, 1), 0.0, time.perf_counter() - started, val, score
            )
        )
        if keeps_epoch(score, best, bool(val_objects)):
            best = best if math.isnan(score) else score
            save_best(epoch, val)
    out.with_suffix(".log.jsonl").write_text(
        "".join(json.dumps(dataclasses.asdict(e)) + "\n" for e in history)
    )
    return history
