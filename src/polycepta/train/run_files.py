"""What a training run of the Polycepta cell writes and reads back: the per-epoch log
entries, the best checkpoint, the resume state ``OUT.last.pt`` and the loss plot."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from polycepta.appearance.checkpoint import CheckpointError, atomic_torch_save, save_checkpoint
from polycepta.appearance.model import Polycepta
from polycepta.train.finetune import BackboneTraining


@dataclass
class EpochLog:
    epoch: int
    steps: int
    loss_f: float
    loss_orth: float
    seconds: float
    validation: dict = field(default_factory=dict)
    score: float = float("nan")
    # With the backbone trained too: the trained backbone's own frame-t embedding on the
    # validation objects (the raw-embedding baseline in the space the estimates now live in).
    backbone_raw: dict = field(default_factory=dict)


def save_resume_state(last_path, run, epoch, model, optimizer, backbone, config) -> None:
    atomic_torch_save(
        {
            "config": _settings(config, backbone),
            "model": model.state_dict(),
            "optimizer": optimizer.state_dict(),
            "balancer": dataclasses.asdict(run.balancer),
            "states": run.states,
            "history": [dataclasses.asdict(e) for e in run.history],
            "step_losses": run.step_losses,
            "best_score": run.best_score,
            "epoch": epoch,
            "torch_rng": torch.get_rng_state(),
            "backbone": None if backbone is None else backbone.trainable.trained_state(),
        },
        last_path,
    )


_RESUME_KEYS = (
    "model",
    "optimizer",
    "balancer",
    "states",
    "history",
    "step_losses",
    "best_score",
    "epoch",
    "torch_rng",
)


def _settings(config, backbone: BackboneTraining | None) -> dict:
    """What a resumed run must share with the run it continues: the TrainConfig fields and
    the backbone's own learning rate (the optimizer's second group)."""
    return {**dataclasses.asdict(config), "backbone_lr": None if backbone is None else backbone.lr}


def _check_same_settings(path: Path, saved: dict | None, now: dict) -> None:
    """A run resumes with the settings it was started with (more epochs allowed): the
    optimizer's saved learning rate would silently win, and the checkpoint would record the
    new settings. Resume files written before settings were saved pass."""
    if saved is None:
        return
    changed = sorted(k for k in now if k != "epochs" and k in saved and saved[k] != now[k])
    if changed:
        was = ", ".join(f"{k} {saved[k]!r} -> {now[k]!r}" for k in changed)
        raise CheckpointError(
            f"{path}: started with other settings ({was}); resume with the same ones, or "
            "delete it to train from the start"
        )


def read_resume_state(
    path: Path,
    model: Polycepta,
    optimizer,
    states_shape,
    backbone: BackboneTraining | None,
    config=None,
) -> dict:
    """Load ``OUT.last.pt`` into ``model`` and ``optimizer`` and return its other contents;
    a damaged file, or one saved for another model, other data or (with ``config``, the
    TrainConfig resumed with) other settings, is a CheckpointError."""
    try:
        saved = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises several types for damaged zip archives and pickles
        raise CheckpointError(
            f"{path}: resume checkpoint is truncated or corrupt ({path.stat().st_size} bytes; "
            f"{type(exc).__name__}); delete it to train from the start"
        ) from None
    missing = [k for k in _RESUME_KEYS if not isinstance(saved, dict) or k not in saved]
    if missing:
        raise CheckpointError(f"{path}: not a training state (missing {', '.join(missing)})")
    if tuple(saved["states"].shape) != tuple(states_shape):
        raise CheckpointError(
            f"{path}: saved for {saved['states'].shape[0]} training objects, not "
            f"{states_shape[0]}: other training data"
        )
    saved_blocks = saved.get("backbone")
    if (saved_blocks is None) != (backbone is None):
        trained = "with" if saved_blocks is not None else "without"
        raise CheckpointError(
            f"{path}: saved {trained} --finetune-backbone; resume with the same setting"
        )
    if config is not None:
        _check_same_settings(path, saved.get("config"), _settings(config, backbone))
    try:
        model.load_state_dict(saved["model"])
        if backbone is not None:
            backbone.trainable.load_trained(saved_blocks, str(path))
        optimizer.load_state_dict(saved["optimizer"])
    except (RuntimeError, ValueError, KeyError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CheckpointError(f"{path}: does not match this model ({first})") from None
    return saved


def save_best(out, model, config, metadata, history, baselines, backbone) -> None:
    """Write ``model`` as the run's kept epoch, the last entry of ``history``."""
    best = history[-1]
    extra = {}
    if backbone is not None:
        extra = {
            "backbone_state": backbone.trainable.trained_state(),
            "finetuned_fingerprint": backbone.trainable.fingerprint(),
            "finetuned_blocks": backbone.trainable.blocks,
            "backbone_lr": backbone.lr,
            "backbone_raw": best.backbone_raw,
        }
    save_checkpoint(
        out,
        model,
        kind="polycepta",
        train_config=dataclasses.asdict(config),
        best_epoch=best.epoch,
        validation=best.validation,
        baselines=baselines,
        history=[dataclasses.asdict(e) for e in history],
        **extra,
        **(metadata or {}),
    )


def plot_losses(path: Path, step_losses: list[float], history: list[EpochLog]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_loss, ax_val) = plt.subplots(1, 2, figsize=(10, 3.5))
    ax_loss.plot(step_losses, lw=0.8)
    ax_loss.set(xlabel="optimiser step", ylabel="balanced loss", title="training loss")
    epochs = [e.epoch for e in history]
    for key in history[-1].validation:
        ax_val.plot(
            epochs,
            [e.validation.get(key, {}).get("margin", np.nan) for e in history],
            marker="o",
            label=f"margin {key}",
        )
    ax_val.set(xlabel="epoch", ylabel="mean margin D1 - D2", title="validation")
    if history[-1].validation:
        ax_val.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
