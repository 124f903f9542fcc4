"""MobileNetV3-small (Howard et al., 2019) as a crop -> 576-d embedding network.

The architecture and parameter names follow torchvision's ``mobilenet_v3_small`` (width 1.0)
``features`` module exactly, so torchvision's checkpoint and the features-only file load as they
are, without importing torchvision. The embedding is the global average of the last
``features`` output (hardswish of a 1x1 conv, 576 channels), i.e. torchvision's classifier input.
"""

from __future__ import annotations

import copy
import hashlib
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import torch
from torch import nn
from torch.nn import functional as F
from torch.nn.utils.fusion import fuse_conv_bn_eval

from polycepta.embedding.weights import read_features_state, require_weights
from polycepta.structures import InputError

FEATURE_DIM = 576  # d_f: channels of the last features layer
RANDOM_INIT_SEED = 0
# torchvision's values for this model (the checkpoint's BatchNorm statistics assume them).
_BN_EPS = 0.001
_BN_MOMENTUM = 0.01
_STEM_CHANNELS = 16
_LAST_EXPANSION = 6  # last 1x1 conv: 96 -> 6 * 96 = 576 channels
_SE_REDUCTION = 4
_CHANNEL_DIVISOR = 8  # channel counts are rounded to multiples of 8 (as in the paper's code)

_BatchNorm = partial(nn.BatchNorm2d, eps=_BN_EPS, momentum=_BN_MOMENTUM)


@dataclass(frozen=True)
class BlockSpec:
    """One inverted-residual block (a row of Table 2 of the MobileNetV3 paper)."""

    in_channels: int
    kernel: int
    expanded: int
    out_channels: int
    use_se: bool
    use_hardswish: bool  # else ReLU
    stride: int


# torchvision's ``_mobilenet_v3_conf("mobilenet_v3_small")`` at width 1.0, no dilation.
SMALL_BLOCKS = (
    BlockSpec(16, 3, 16, 16, True, False, 2),
    BlockSpec(16, 3, 72, 24, False, False, 2),
    BlockSpec(24, 3, 88, 24, False, False, 1),
    BlockSpec(24, 5, 96, 40, True, True, 2),
    BlockSpec(40, 5, 240, 40, True, True, 1),
    BlockSpec(40, 5, 240, 40, True, True, 1),
    BlockSpec(40, 5, 120, 48, True, True, 1),
    BlockSpec(48, 5, 144, 48, True, True, 1),
    BlockSpec(48, 5, 288, 96, True, True, 2),
    BlockSpec(96, 5, 576, 96, True, True, 1),
    BlockSpec(96, 5, 576, 96, True, True, 1),
)


def make_divisible(value: float, divisor: int = _CHANNEL_DIVISOR) -> int:
    """Round to the nearest multiple of ``divisor``, never going below 90% of ``value``."""
    rounded = max(divisor, int(value + divisor / 2) // divisor * divisor)
    return rounded + divisor if rounded < 0.9 * value else rounded


class ConvBNAct(nn.Sequential):
    """Conv (no bias) -> BatchNorm -> optional activation; names ``0``, ``1`` as torchvision."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel: int,
        stride: int = 1,
        groups: int = 1,
        activation: type[nn.Module] | None = None,
    ):
        layers: list[nn.Module] = [
            nn.Conv2d(
                in_channels,
                out_channels,
                kernel,
                stride=stride,
                padding=(kernel - 1) // 2,
                groups=groups,
                bias=False,
            ),
            _BatchNorm(out_channels),
        ]
        if activation is not None:
            layers.append(activation())
        super().__init__(*layers)


class SqueezeExcitation(nn.Module):
    """Channel gate: x * hardsigmoid(fc2(relu(fc1(mean(x))))); 1x1 convs named ``fc1``/``fc2``."""

    def __init__(self, channels: int, squeeze_channels: int):
        super().__init__()
        self.fc1 = nn.Conv2d(channels, squeeze_channels, 1)
        self.fc2 = nn.Conv2d(squeeze_channels, channels, 1)
        self.activation = nn.ReLU()
        self.scale_activation = nn.Hardsigmoid()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        scale = F.adaptive_avg_pool2d(x, 1)
        scale = self.scale_activation(self.fc2(self.activation(self.fc1(scale))))
        return scale * x


class InvertedResidual(nn.Module):
    """Expand (1x1) -> depthwise (kxk) -> [SE] -> project (1x1), residual when shapes allow."""

    def __init__(self, spec: BlockSpec):
        super().__init__()
        activation = nn.Hardswish if spec.use_hardswish else nn.ReLU
        layers: list[nn.Module] = []
        if spec.expanded != spec.in_channels:
            layers.append(ConvBNAct(spec.in_channels, spec.expanded, 1, activation=activation))
        layers.append(
            ConvBNAct(
                spec.expanded,
                spec.expanded,
                spec.kernel,
                stride=spec.stride,
                groups=spec.expanded,
                activation=activation,
            )
        )
        if spec.use_se:
            squeeze = make_divisible(spec.expanded // _SE_REDUCTION)
            layers.append(SqueezeExcitation(spec.expanded, squeeze))
        layers.append(ConvBNAct(spec.expanded, spec.out_channels, 1))
        self.block = nn.Sequential(*layers)
        self.use_residual = spec.stride == 1 and spec.in_channels == spec.out_channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.block(x)
        return out + x if self.use_residual else out


class Backbone(nn.Module):
    """MobileNetV3-small features + global average pool.

    forward: (n, 3, H, W) float32 ImageNet-normalised RGB -> (n, 576) float32. Any H, W >= 1.
    """

    dim = FEATURE_DIM

    def __init__(self) -> None:
        super().__init__()
        last = SMALL_BLOCKS[-1].out_channels
        self.features = nn.Sequential(
            ConvBNAct(3, _STEM_CHANNELS, 3, stride=2, activation=nn.Hardswish),
            *(InvertedResidual(spec) for spec in SMALL_BLOCKS),
            ConvBNAct(last, _LAST_EXPANSION * last, 1, activation=nn.Hardswish),
        )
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
        return torch.flatten(F.adaptive_avg_pool2d(self.features(x), 1), 1)


def load_backbone(
    weights: str | Path | None = None,
    *,
    allow_download: bool = False,
    random_init: bool = False,
    seed: int = RANDOM_INIT_SEED,
) -> Backbone:
    """The backbone with ImageNet weights, in eval mode, on CPU.

    Args:
        weights: path of a checkpoint (torchvision full or features-only); ``None`` resolves it
            as described in :mod:`polycepta.embedding.weights`.
        allow_download: fetch torchvision's checkpoint into the user cache dir when no file is
            found (also enabled by ``$POLYCEPTA_ALLOW_DOWNLOAD=1``).
        random_init: skip the weights and initialise from ``seed`` instead (deterministic, and
            the global RNG is left untouched). For demos without the file only: such embeddings
            carry no learned appearance information.
    Raises:
        WeightsNotFoundError: no weights anywhere (message lists the places searched).
        InputError: the file is corrupt or not a MobileNetV3-small checkpoint.
    """
    if random_init:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            model = Backbone()
    else:
        model = Backbone()
        path = require_weights(weights, allow_download=allow_download)
        model.load_state_dict(read_features_state(path, model.state_dict()), strict=True)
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
