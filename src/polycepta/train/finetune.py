"""Training the backbone end to end from crops (``polycepta train --finetune-backbone``).

The frozen-backbone path reads every appearance's embedding from the cache. Here the crops of
every training and validation appearance are cut once (uint8, in the flat order of the objects,
object 0's appearances first) and embedded again at every step by the backbone being trained,
so that L_f, L_orth and L_p reach its weights (paper: Learning Strategy, Fig. training pipeline:
X_{t+1} also "passes through MobileNetV3-small").

BatchNorm keeps the ImageNet statistics (its layers stay in eval mode while the weights train):
a contrastive batch is a few dozen crops of the same few people, whose statistics would replace
ImageNet's with those of one street, and the tracker runs the backbone in eval mode anyway.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from tqdm import tqdm

from polycepta.data.sequences import ObjectSequence, flat_offsets
from polycepta.embedding.backbone import Backbone, backbone_fingerprint, load_trained_blocks
from polycepta.embedding.crops import CropConfig, crop_pixels, normalise
from polycepta.io.frames import read_image
from polycepta.io.mot import read_seqinfo
from polycepta.structures import PolyceptaError

# Crops embedded per forward pass when embedding a whole split (validation): bounds memory.
_EMBED_BATCH = 256


def _in_batches(fn, rows: np.ndarray, progress: bool = False, desc: str = "") -> np.ndarray:
    """``fn`` over ``rows`` in chunks of _EMBED_BATCH, without gradients, concatenated."""
    starts = range(0, len(rows), _EMBED_BATCH)
    with torch.no_grad():
        parts = [
            fn(rows[s : s + _EMBED_BATCH]).cpu().numpy()
            for s in tqdm(starts, desc=desc, unit="batch", disable=not progress)
        ]
    return np.concatenate(parts) if parts else np.zeros((0,), np.float32)


def appearance_crops(
    objects: list[ObjectSequence],
    folders: dict[str, Path],
    crop: CropConfig,
    progress: bool = True,
) -> np.ndarray:
    """Every appearance's crop, (E, h, w, 3) uint8 RGB, in the objects' flat order.

    ``folders`` maps each object's scene (the sequence name) to its sequence folder. Each frame
    is decoded once. An appearance whose box gives no valid crop is an error: training objects
    only hold appearances whose cached embedding was valid, so it means the images changed.
    """
    offsets = flat_offsets(objects)
    crops = np.zeros((int(offsets[-1]), crop.height, crop.width, 3), dtype=np.uint8)
    by_frame: dict[tuple[str, int], list[tuple[int, np.ndarray]]] = defaultdict(list)
    for index, obj in enumerate(objects):
        if obj.boxes is None:
            raise PolyceptaError(
                f"{obj.scene} object {obj.track_id}: no boxes; end-to-end training needs the "
                "appearances' boxes (build objects with data.sequences.object_sequences)"
            )
        for position, frame in enumerate(obj.frames.tolist()):
            by_frame[(obj.scene, frame)].append(
                (int(offsets[index]) + position, obj.boxes[position])
            )
    infos = {}
    for scene, frame in tqdm(sorted(by_frame), desc="cropping", unit="frame", disable=not progress):
        if scene not in infos:
            if scene not in folders:
                raise PolyceptaError(f"no sequence folder for scene {scene!r}")
            infos[scene] = read_seqinfo(Path(folders[scene]) / "seqinfo.ini")
        rows, boxes = zip(*by_frame[(scene, frame)], strict=True)
        path = infos[scene].image_path(frame)
        cut, valid = crop_pixels(read_image(path), np.stack(boxes), crop)
        if not valid.all():
            raise PolyceptaError(
                f"{path}: {int((~valid).sum())} training boxes give no valid crop; the images "
                "differ from those the embedding cache was built from"
            )
        crops[list(rows)] = cut
    return crops


class TrainableBackbone(nn.Module):
    """The backbone with its last ``blocks`` feature modules trainable and the others frozen.

    ``blocks`` None trains every module of ``backbone.features``. The frozen modules (with
    BatchNorm in eval mode) always give the same output for a crop, so :meth:`inputs` runs
    them once per crop and the training steps start from their output: what the trained blocks
    see, (E, c, h', w') float32, or the uint8 crops themselves when every block trains.
    """

    def __init__(self, backbone: Backbone, blocks: int | None = None):
        super().__init__()
        total = len(backbone.features)
        if blocks is not None and not 1 <= blocks <= total:
            raise PolyceptaError(f"finetune blocks must be in 1..{total}, got {blocks}")
        self.backbone = backbone
        self.blocks = total if blocks is None else blocks
        self.first_trained = total - self.blocks
        for index, module in enumerate(backbone.features):
            module.requires_grad_(index >= self.first_trained)
        # The BNNeck (the shipped ReID backbone's; Identity otherwise) stays as shipped, as
        # its BatchNorm statistics do: the cell learns on the features tracking embeds.
        backbone.neck.requires_grad_(False)
        self.train(False)

    def train(self, mode: bool = True) -> TrainableBackbone:
        super().train(mode)
        for module in self.modules():  # ImageNet statistics stay (see the module docstring)
            if isinstance(module, nn.modules.batchnorm._BatchNorm):
                module.eval()
        return self

    def trained_names(self) -> list[str]:
        """State-dict keys of the trained blocks (parameters and BatchNorm buffers)."""
        prefixes = tuple(
            f"features.{i}." for i in range(self.first_trained, len(self.backbone.features))
        )
        return [k for k in self.backbone.state_dict() if k.startswith(prefixes)]

    def trained_state(self) -> dict[str, torch.Tensor]:
        """The trained blocks' tensors, what a checkpoint must carry on top of the base weights
        (on the CPU, wherever the backbone trains)."""
        state = self.backbone.state_dict()
        return {k: state[k].detach().cpu().clone() for k in self.trained_names()}

    @property
    def device(self) -> torch.device:
        """Where the backbone runs (``backbone.to(device)`` before wrapping it); its inputs
        go there and its embeddings come back to the CPU, where the cell trains."""
        return next(self.backbone.parameters()).device

    def load_trained(self, state: dict[str, torch.Tensor], source: str) -> None:
        """Restore the trained blocks from :meth:`trained_state` (a resume file's copy)."""
        if sorted(state) != sorted(self.trained_names()):
            raise ValueError(f"{source}: other trained backbone blocks")
        load_trained_blocks(self.backbone, state, source)

    def fingerprint(self) -> str:
        return backbone_fingerprint(self.backbone)

    def inputs(self, crops: np.ndarray, progress: bool = False) -> np.ndarray:
        """What the trained blocks take for each crop (E, h, w, 3) uint8 (see the class)."""
        if self.first_trained == 0:
            return crops
        frozen = self.backbone.features[: self.first_trained]
        device = self.device
        return _in_batches(
            lambda c: frozen(normalise(c).to(device)), crops, progress, "frozen blocks"
        )

    def forward(self, inputs: np.ndarray) -> torch.Tensor:
        """Rows of :meth:`inputs` -> (k, 576) float32 embeddings."""
        if self.first_trained == 0:
            z = normalise(inputs)  # (k, 3, h, w)
        else:
            z = torch.from_numpy(np.ascontiguousarray(inputs))  # (k, c, h', w')
        z = self.backbone.features[self.first_trained :](z.to(self.device))
        pooled = torch.flatten(F.adaptive_avg_pool2d(z, 1), 1)
        return self.backbone.neck(pooled).cpu()  # (k, 576); gradients flow back to the device

    def embed(self, inputs: np.ndarray) -> np.ndarray:
        """Embeddings of many rows of :meth:`inputs` in eval mode, (E, 576) float32."""
        if len(inputs) == 0:
            return np.zeros((0, self.backbone.dim), dtype=np.float32)
        return _in_batches(self, inputs)


@dataclass
class BackboneTraining:
    """What the training loop needs to train the backbone too.

    trainable: the backbone with its trained and frozen blocks.
    train_inputs: the backbone's :meth:`TrainableBackbone.inputs` for every training
        appearance, in the training objects' flat order (E_train rows).
    val_inputs: the same for the validation objects (E_val rows).
    lr: learning rate of the backbone's weights (the cell keeps TrainConfig.lr).
    """

    trainable: TrainableBackbone
    train_inputs: np.ndarray
    val_inputs: np.ndarray
    lr: float = 1e-4

    @classmethod
    def from_crops(
        cls,
        trainable: TrainableBackbone,
        train_crops: np.ndarray,
        val_crops: np.ndarray,
        lr: float = 1e-4,
        progress: bool = False,
    ) -> BackboneTraining:
        """From the uint8 crops (E, h, w, 3) of the training and validation appearances."""
        return cls(
            trainable,
            trainable.inputs(train_crops, progress),
            trainable.inputs(val_crops, progress),
            lr,
        )

    def __post_init__(self) -> None:
        if not self.lr > 0:
            raise PolyceptaError(f"backbone learning rate must be > 0, got {self.lr}")


def with_embeddings(objects: list[ObjectSequence], embeddings: np.ndarray) -> list[ObjectSequence]:
    """Copies of ``objects`` holding rows of ``embeddings`` (E, d_f) in their flat order."""
    offsets = flat_offsets(objects)
    if offsets[-1] != len(embeddings):
        raise ValueError(f"{len(embeddings)} embeddings for {offsets[-1]} appearances")
    return [
        replace(o, embeddings=embeddings[offsets[i] : offsets[i + 1]])
        for i, o in enumerate(objects)
    ]
