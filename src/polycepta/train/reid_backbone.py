"""Training the whole MobileNetV3-small as a person-ReID network (``polycepta train-reid``).

Two objectives, one command:

* ``bnneck`` (the default, ours): the strong ReID baseline of Luo et al. (2019). The pooled
  576-d feature feeds a batch-hard triplet loss (Hermans et al., 2017); after a BatchNorm1d
  "neck" it feeds a bias-free identity classifier trained with label-smoothed cross-entropy.
  The shipped embedding is the neck's output (576-d, compared by cosine).
* ``paper``: the paper's own ReID baseline (Qualitative Appearance-State Evolution): L_f, the
  InfoNCE loss over pairs of appearances of the same objects, with the other pairs of the batch
  as negatives; no classifier, no neck. Batches hold P identities x 2 images.

Both start from the ImageNet weights and keep the output at d_f = 576. Checkpoints are written
atomically every epoch (``OUT.resume.pt``), with a per-epoch log (``OUT.log.jsonl``) and plot
(``OUT.png``); ``resume=True`` continues a killed run exactly where its last epoch ended.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from tqdm import tqdm

from polycepta.devices import resolve_device
from polycepta.embedding.backbone import Backbone, save_backbone_file
from polycepta.embedding.reid_eval import ReidScores, score_split
from polycepta.io.files import atomic_torch_save, write_text_atomic
from polycepta.io.reid_folders import ReidSplit
from polycepta.structures import PolyceptaError
from polycepta.train.distributed import World
from polycepta.train.losses import contrastive_loss
from polycepta.train.reid_config import ReidTrainConfig
from polycepta.train.reid_data import IdentitySampler, augment

_CLASSIFIER_INIT_STD = 0.001  # Luo et al.: a near-zero classifier keeps early gradients small


class ReidNetwork(nn.Module):
    """Backbone + identity classifier: (B, 3, H, W) -> (pooled (B, 576), logits (B, C))."""

    def __init__(self, backbone: Backbone, classes: int):
        super().__init__()
        self.backbone = backbone
        self.classifier = nn.Linear(backbone.dim, max(classes, 1), bias=False)
        nn.init.normal_(self.classifier.weight, std=_CLASSIFIER_INIT_STD)
        if isinstance(backbone.neck, nn.BatchNorm1d):
            backbone.neck.bias.requires_grad_(False)  # BNNeck: no shift before the classifier

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        pooled = self.backbone.pooled(x)
        return pooled, self.classifier(self.backbone.neck(pooled))


def batch_hard_triplet(features: torch.Tensor, labels: torch.Tensor, margin: float) -> torch.Tensor:
    """Mean over anchors of max(0, d(hardest positive) - d(hardest negative) + margin), with
    Euclidean distances between the rows of ``features`` (B, d); ``labels`` (B,)."""
    squared = features.pow(2).sum(1)
    dist = (squared[:, None] + squared[None, :] - 2 * features @ features.T).clamp_min(1e-12)
    dist = dist.sqrt()
    same = labels[:, None] == labels[None, :]
    hardest_positive = dist.masked_fill(~same, 0.0).amax(1)
    hardest_negative = dist.masked_fill(same, math.inf).amin(1)
    return F.relu(hardest_positive - hardest_negative + margin).mean()


def reid_loss(
    network: nn.Module, batch: torch.Tensor, labels: torch.Tensor, config: ReidTrainConfig
) -> tuple[torch.Tensor, dict[str, float]]:
    """The objective of ``config`` on one batch; returns (loss, its parts for the log)."""
    pooled, logits = network(batch)
    if config.objective == "paper":
        # Rows come in identity groups of K = 2: the pair (2i, 2i + 1) is one object.
        loss = contrastive_loss(pooled[0::2], pooled[1::2], config.tau_f)
        return loss, {"L_f": float(loss.detach())}
    ident = F.cross_entropy(logits, labels, label_smoothing=config.label_smoothing)
    triplet = batch_hard_triplet(pooled, labels, config.margin)
    return ident + triplet, {"id": float(ident.detach()), "triplet": float(triplet.detach())}


@dataclass
class ReidData:
    """What training reads: crops (N, H, W, 3) uint8 and their labels (N,) int64 in 0..C-1;
    the held-out identities' query / gallery split and its crops (Market protocol)."""

    crops: np.ndarray
    labels: np.ndarray
    val: ReidSplit
    val_query_crops: np.ndarray
    val_gallery_crops: np.ndarray


def validate(backbone: Backbone, data: ReidData) -> ReidScores:
    """Rank-k and mAP of ``backbone`` on the validation identities."""
    return score_split(backbone, data.val, data.val_query_crops, data.val_gallery_crops)


def make_backbone(config: ReidTrainConfig, imagenet: Backbone) -> Backbone:
    """A trainable backbone of the config's shape holding the ImageNet weights."""
    backbone = Backbone(
        last_stride=config.last_stride,
        neck=config.objective == "bnneck",
        input_size=config.input_size,
    )
    missing, unexpected = backbone.load_state_dict(imagenet.state_dict(), strict=False)
    if unexpected or any(not k.startswith("neck.") for k in missing):
        raise PolyceptaError("the starting weights are not MobileNetV3-small features")
    return backbone


def train_reid_backbone(
    imagenet: Backbone,
    data: ReidData,
    config: ReidTrainConfig,
    out: Path,
    metadata: dict | None = None,
    resume: bool = False,
    progress: bool = True,
    device: str = "cpu",
) -> list[dict]:
    """Train; writes the backbone to ``out`` after every epoch (the last epoch's is the result,
    no selection on validation), ``out.resume.pt``, ``out.log.jsonl`` and ``out.png``.
    ``device``: where the network trains (:func:`polycepta.devices.resolve_device`); crops are
    augmented on the CPU and moved there per batch."""
    out = Path(out)
    world = World.current()
    device = resolve_device(device)
    torch.manual_seed(config.seed)
    network = ReidNetwork(make_backbone(config, imagenet), int(data.labels.max()) + 1)
    network = network.to(device, memory_format=torch.channels_last)
    optimizer = torch.optim.Adam(
        [p for p in network.parameters() if p.requires_grad],
        lr=config.lr,
        weight_decay=config.weight_decay,
    )
    sampler = IdentitySampler(data.labels, config.identities, config.k)
    history: list[dict] = []
    start_epoch = 0
    if resume:
        start_epoch, history = _restore(out, network, optimizer, config)
    model = world.wrap(network)
    for epoch in range(start_epoch, config.epochs):
        started = time.perf_counter()
        sums, steps = _train_epoch(
            model, network, optimizer, sampler, data, config, epoch, progress, world
        )
        if not world.is_main:
            continue
        scores = validate(network.backbone, data)
        history.append(
            {
                "epoch": epoch + 1,
                "steps": steps,
                "seconds": round(time.perf_counter() - started, 1),
                "lr": config.lr_at(epoch + 1 - 1e-9),
                **{f"loss_{k}": v / max(steps, 1) for k, v in sums.items()},
                **{f"val_{k}": v for k, v in scores.as_dict().items()},
            }
        )
        _save(out, network, optimizer, config, history, metadata)
        if progress:
            last = history[-1]
            tqdm.write(
                f"epoch {epoch + 1}: {last['seconds']:.0f} s, validation Rank-1 "
                f"{100 * last['val_rank1']:.1f}%, mAP {100 * last['val_mAP']:.1f}%"
            )
    return history


def _train_epoch(
    model, network, optimizer, sampler, data: ReidData, config, epoch, progress, world
) -> tuple[dict, int]:
    """One pass over the identity sampler; returns the summed loss parts and the step count."""
    rng = np.random.default_rng([config.seed, epoch])
    network.train()
    sums, steps = {}, 0
    steps_per_epoch = len(sampler)
    batches = tqdm(
        sampler.epoch(rng),
        total=steps_per_epoch,
        desc=f"reid epoch {epoch + 1}/{config.epochs}",
        disable=not (progress and world.is_main),
        leave=False,
    )
    for step, rows in enumerate(batches):
        rows = np.array_split(rows.reshape(-1, config.k), world.size)[world.rank].ravel()
        for group in optimizer.param_groups:
            group["lr"] = config.lr_at(epoch + step / max(steps_per_epoch, 1))
        device = next(network.parameters()).device
        batch = augment(data.crops[rows], rng, config.augment).to(device)
        labels = torch.from_numpy(data.labels[rows]).to(device)
        loss, parts = reid_loss(model, batch, labels, config)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        for key, value in parts.items():
            sums[key] = sums.get(key, 0.0) + value
        steps += 1
        batches.set_postfix(loss=f"{float(loss.detach()):.3f}")
    return sums, steps


def _save(out: Path, network, optimizer, config, history, metadata) -> None:
    last = history[-1]
    card = {
        **(metadata or {}),
        "train_config": dataclasses.asdict(config),
        "epochs_trained": last["epoch"],
        "validation": {k[4:]: v for k, v in last.items() if k.startswith("val_")},
    }
    save_backbone_file(out, network.backbone, card)
    atomic_torch_save(
        {
            "network": network.state_dict(),
            "optimizer": optimizer.state_dict(),
            "config": dataclasses.asdict(config),
            "history": history,
        },
        _resume_path(out),
    )
    text = "".join(json.dumps(entry) + "\n" for entry in history)
    write_text_atomic(out.with_suffix(".log.jsonl"), text)
    plot_reid_history(out.with_suffix(".png"), history)


def _resume_path(out: Path) -> Path:
    return out.with_suffix(".resume.pt")


def _restore(out: Path, network, optimizer, config: ReidTrainConfig) -> tuple[int, list[dict]]:
    path = _resume_path(out)
    if not path.is_file():
        return 0, []  # nothing to resume: a fresh start, as the user asked for the same run
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
        saved_config = state["config"]
    except Exception as exc:  # torch raises several types for damaged archives and pickles
        raise PolyceptaError(
            f"{path}: resume file is truncated or corrupt ({type(exc).__name__}); delete it "
            "to train from the start"
        ) from None
    # Through JSON, so that tuples and lists of the same values compare equal.
    saved = json.loads(json.dumps(saved_config))
    wanted = json.loads(json.dumps(dataclasses.asdict(config)))
    if saved != wanted:
        differ = sorted(k for k in wanted if wanted[k] != saved.get(k))
        raise PolyceptaError(
            f"{path}: was trained with other settings ({', '.join(differ)}); "
            "resume with the same options or choose another --out"
        )
    try:
        network.load_state_dict(state["network"])
        optimizer.load_state_dict(state["optimizer"])
    except (RuntimeError, ValueError, KeyError) as exc:  # e.g. another number of identities
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise PolyceptaError(
            f"{path}: saved for other training data ({first[:120]}); resume on the same "
            "identities or choose another --out"
        ) from None
    history = state["history"]
    return (history[-1]["epoch"] if history else 0), history


def plot_reid_history(path: Path, history: list[dict]) -> None:
    """Training losses and validation Rank-1 / mAP per epoch, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = [h["epoch"] for h in history]
    fig, (ax_loss, ax_val) = plt.subplots(1, 2, figsize=(10, 3.5))
    for key in [k for k in history[-1] if k.startswith("loss_")]:
        ax_loss.plot(epochs, [h.get(key, np.nan) for h in history], marker=".", label=key[5:])
    ax_loss.set(xlabel="epoch", ylabel="mean loss", title="training loss")
    ax_loss.legend()
    ax_val.plot(epochs, [100 * h["val_rank1"] for h in history], marker=".", label="Rank-1")
    ax_val.plot(epochs, [100 * h["val_mAP"] for h in history], marker=".", label="mAP")
    ax_val.set(xlabel="epoch", ylabel="%", title="validation identities", ylim=(0, 100))
    ax_val.grid(alpha=0.3)
    ax_val.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
