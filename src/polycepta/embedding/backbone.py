"""MobileNetV3-small (Howard et al., 2019) as a crop -> 576-d embedding network: the second
step of the loading path (a :class:`~polycepta.embedding.weights.WeightsFile` -> a
:class:`Backbone`, in :func:`backbone_from`; the embedder's runtime and device come after).

The architecture and parameter names follow torchvision's ``mobilenet_v3_small`` (width 1.0)
``features`` module exactly, so torchvision's checkpoint and the features-only file load as they
are, without importing torchvision. The embedding is the global average of the last
``features`` output (hardswish of a 1x1 conv, 576 channels), i.e. torchvision's classifier input.
"""

from __future__ import annotations

import copy
import hashlib
import json
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path

import torch
from torch import nn
from torch.nn import functional as F
from torch.nn.utils.fusion import fuse_conv_bn_eval

from polycepta.embedding.mobilenet import SMALL_BLOCKS, ConvBNAct, InvertedResidual
from polycepta.embedding.weights import (
    BACKBONE_FORMAT,
    WeightsFile,
    load_state_file,
    read_weights,
)
from polycepta.embedding.weights import (
    SHIPPED_BACKBONE as SHIPPED_BACKBONE,  # re-exported: callers look for it here
)
from polycepta.io.files import atomic_torch_save
from polycepta.structures import InputError

FEATURE_DIM = 576  # d_f: channels of the last features layer
BACKBONE_FORMAT_VERSION = 1
RANDOM_INIT_SEED = 0
_STEM_CHANNELS = 16
_LAST_EXPANSION = 6  # last 1x1 conv: 96 -> 6 * 96 = 576 channels


IMAGENET_INPUT_SIZE = (256, 128)  # (H, W) the tracker crops to for the ImageNet weights
_LAST_STRIDED_BLOCK = max(i for i, spec in enumerate(SMALL_BLOCKS) if spec.stride == 2)


class Backbone(nn.Module):
    """MobileNetV3-small features + global average pool [+ BNNeck].

    forward: (n, 3, H, W) float32 ImageNet-normalised RGB -> (n, 576) float32. Any H, W >= 1;
    ``input_size`` (H, W) is the size its weights were trained for (the crop size to use).

    Args:
        last_stride: stride of the last strided block. 1 is the person-ReID variant (Sun et
            al., 2018; Luo et al., 2019): a twice finer last feature map, same weights.
        neck: end with a BatchNorm1d over the pooled 576-d feature (BNNeck, Luo et al., 2019),
            which a ReID network is trained through; without it the feature is the pooled
            map, torchvision's classifier input. An eval-mode BatchNorm is a fixed affine map.
        input_size: (H, W) stated to users of the module.
    """

    dim = FEATURE_DIM

    def __init__(
        self,
        last_stride: int = 2,
        neck: bool = False,
        input_size: tuple[int, int] = IMAGENET_INPUT_SIZE,
    ) -> None:
        super().__init__()
        last = SMALL_BLOCKS[-1].out_channels
        specs = list(SMALL_BLOCKS)
        specs[_LAST_STRIDED_BLOCK] = replace(specs[_LAST_STRIDED_BLOCK], stride=last_stride)
        self.features = nn.Sequential(
            ConvBNAct(3, _STEM_CHANNELS, 3, stride=2, activation=nn.Hardswish),
            *(InvertedResidual(spec) for spec in specs),
            ConvBNAct(last, _LAST_EXPANSION * last, 1, activation=nn.Hardswish),
        )
        # Identity has no tensors: without the neck, state dict and fingerprint are torchvision's.
        self.neck: nn.Module = nn.BatchNorm1d(FEATURE_DIM) if neck else nn.Identity()
        self.last_stride = last_stride
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """torchvision's initialisation (Kaiming-normal convs, unit BatchNorm), global RNG."""
        for module in self.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.kaiming_normal_(module.weight, mode="fan_out")
                if module.bias is not None:
                    nn.init.zeros_(module.bias)
            elif isinstance(module, nn.BatchNorm2d):
                nn.init.ones_(module.weight)
                nn.init.zeros_(module.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.neck(self.pooled(x))

    def pooled(self, x: torch.Tensor) -> torch.Tensor:
        """(n, 3, H, W) -> (n, 576) before the neck (the metric-loss feature of BNNeck)."""
        return torch.flatten(F.adaptive_avg_pool2d(self.features(x), 1), 1)


def load_backbone(
    weights: str | Path | None = None,
    *,
    random_init: bool = False,
    seed: int = RANDOM_INIT_SEED,
    imagenet: bool = False,
    allow_download: bool = False,
) -> Backbone:
    """The backbone, in eval mode, on CPU: by default the person-ReID MobileNetV3-small shipped
    with the package (:data:`SHIPPED_BACKBONE`, see its model card).

    Args:
        weights: a backbone file written by :func:`save_backbone_file` (``polycepta
            train-reid``), or torchvision's ImageNet checkpoint (full or features-only);
            ``None``: ``$POLYCEPTA_BACKBONE_WEIGHTS`` if set, else the shipped backbone.
        random_init: skip the weights and initialise from ``seed`` instead (deterministic, and
            the global RNG is left untouched). For tests only: such embeddings carry no learned
            appearance information.
        imagenet: torchvision's ImageNet weights, found as :func:`read_weights` describes (the
            user cache folder; a download only with ``allow_download``): ``train-reid``'s start.
    Returns:
        a module mapping (n, 3, H, W) ImageNet-normalised RGB to (n, 576), with ``input_size``
        (H, W) the crop size its weights were trained for.
    Raises:
        WeightsNotFoundError: a named file does not exist.
        InputError: the file is corrupt or not a MobileNetV3-small checkpoint.
    """
    if random_init:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            return Backbone().eval()
    file = read_weights(weights, imagenet=imagenet, allow_download=allow_download)
    if imagenet and file.is_backbone_file:
        raise InputError(file.path, "is a train-reid backbone file, not ImageNet weights")
    return backbone_from(file)


def load_imagenet_backbone(
    weights: str | Path | None = None, *, allow_download: bool = False
) -> Backbone:
    """torchvision's ImageNet MobileNetV3-small: ``load_backbone(imagenet=True)``."""
    return load_backbone(weights, imagenet=True, allow_download=allow_download)


def backbone_from(file: WeightsFile) -> Backbone:
    """The backbone a weights file holds, in eval mode, told apart by its content: a
    ``train-reid`` file (its shape and ``.metadata``) or ImageNet weights (either layout)."""
    if file.is_backbone_file:
        return _backbone_from(file.content, file.path)
    model = Backbone()
    state = features_state(file.content, model.state_dict(), file.path)
    model.load_state_dict(state, strict=True)
    return model.eval()


_FEATURES_PREFIX = "features."
_SEQUENTIAL_PREFIX = "0."
_CLASSIFIER_PREFIX = "classifier."
_KEYS_SHOWN = 3  # enough to recognise the layout in an error message


def features_state(raw, expected: Mapping[str, torch.Tensor], path: str | Path) -> dict:
    """A loaded ImageNet checkpoint (either layout) as a ``features.*`` state dict with
    exactly the keys of ``expected`` (the target module's state dict); ``path`` names the
    file in errors.

    Raises:
        InputError: not a state dict of tensors, missing or unexpected keys, wrong shapes.
    """
    if not isinstance(raw, Mapping) or not all(isinstance(v, torch.Tensor) for v in raw.values()):
        raise InputError(path, "is not a state dict of tensors")
    state = {}
    unexpected = []
    for key, value in raw.items():
        if key.startswith(_CLASSIFIER_PREFIX):
            continue  # torchvision's ImageNet head; the embedding stops before it
        if key.startswith(_SEQUENTIAL_PREFIX):
            key = _FEATURES_PREFIX + key[len(_SEQUENTIAL_PREFIX) :]
        if key in expected:
            state[key] = value
        else:
            unexpected.append(key)
    missing = [k for k in expected if k not in state]
    if missing or unexpected:
        raise InputError(
            path,
            "is not a MobileNetV3-small checkpoint: "
            f"{len(missing)} missing keys {_first(missing)}, "
            f"{len(unexpected)} unexpected keys {_first(unexpected)}",
        )
    wrong = [k for k, v in state.items() if v.shape != expected[k].shape]
    if wrong:
        k = wrong[0]
        raise InputError(
            path,
            f"{len(wrong)} tensors have the wrong shape, e.g. {k}: "
            f"{tuple(state[k].shape)} instead of {tuple(expected[k].shape)}",
        )
    return state


def _first(keys: list[str]) -> str:
    shown = ", ".join(keys[:_KEYS_SHOWN])
    return f"[{shown}{', ...' if len(keys) > _KEYS_SHOWN else ''}]"


def save_backbone_file(path: str | Path, backbone: Backbone, metadata: dict | None = None) -> Path:
    """Write a backbone with its shape (input size, last stride, neck) and a metadata dict
    (plain JSON values), atomically."""
    payload = {
        "format": BACKBONE_FORMAT,
        "version": BACKBONE_FORMAT_VERSION,
        "input_size": list(backbone.input_size),
        "last_stride": backbone.last_stride,
        "neck": isinstance(backbone.neck, nn.BatchNorm1d),
        "state": {k: v.detach().cpu().clone() for k, v in backbone.state_dict().items()},
        "metadata": json.loads(json.dumps(metadata or {})),
    }
    return atomic_torch_save(payload, path)


def read_backbone_file(path: str | Path) -> Backbone:
    """A backbone written by :func:`save_backbone_file`, in eval mode; its metadata dict is
    ``.metadata``."""
    return _backbone_from(load_state_file(path), path)


def _backbone_from(payload, path: str | Path) -> Backbone:
    if not isinstance(payload, dict) or payload.get("format") != BACKBONE_FORMAT:
        raise InputError(path, "is not a polycepta backbone file (train one with train-reid)")
    if payload.get("version") != BACKBONE_FORMAT_VERSION:
        raise InputError(path, f"backbone file version {payload.get('version')} is not supported")
    try:
        model = Backbone(
            last_stride=int(payload["last_stride"]),
            neck=bool(payload["neck"]),
            input_size=tuple(payload["input_size"]),
        )
        model.load_state_dict(payload["state"], strict=True)
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise InputError(path, f"damaged backbone file: {exc}") from None
    model.metadata = payload.get("metadata", {})
    return model.eval()


def fuse_batchnorm(backbone: nn.Module) -> nn.Module:
    """An inference copy with each Conv2d -> BatchNorm2d pair folded into one biased Conv2d.

    Equal to ``backbone`` in eval mode up to float rounding, with a third fewer memory passes;
    modules other than :class:`ConvBNAct` are left as they are. ``backbone`` is not modified.
    """
    fused = copy.deepcopy(backbone).eval()
    for module in fused.modules():
        if isinstance(module, ConvBNAct):
            module[0] = fuse_conv_bn_eval(module[0], module[1])
            module[1] = nn.Identity()
    return fused


def backbone_fingerprint(module: nn.Module) -> str:
    """Hex sha256 of a module's parameters and buffers (names, dtypes, shapes and values).

    Identifies what the embeddings depend on, independently of the file layout: torchvision's
    checkpoint and the features-only file of the same weights give the same fingerprint.
    """
    digest = hashlib.sha256()
    for name, tensor in sorted(module.state_dict().items()):
        value = tensor.detach().cpu().contiguous()
        digest.update(f"{name}:{value.dtype}:{tuple(value.shape)};".encode())
        digest.update(value.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def load_trained_blocks(
    backbone: Backbone, state: dict[str, torch.Tensor], source: str
) -> Backbone:
    """Overwrite ``backbone``'s tensors with a checkpoint's trained blocks (in place; returned
    in eval mode). ``state`` holds state-dict entries of some of its modules; ``source`` names
    the file in errors."""
    expected = backbone.state_dict()
    unknown = sorted(set(state) - set(expected))
    if unknown:
        raise InputError(source, f"backbone tensors not in MobileNetV3-small: {unknown[:3]}")
    for name, tensor in state.items():
        if tuple(tensor.shape) != tuple(expected[name].shape):
            raise InputError(
                source,
                f"backbone tensor {name} is {tuple(tensor.shape)}, expected "
                f"{tuple(expected[name].shape)}",
            )
    backbone.load_state_dict(state, strict=False)
    return backbone.eval()
