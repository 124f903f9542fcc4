"""The layers of MobileNetV3-small (Howard et al., 2019) with torchvision's parameter names:
the block table, the conv-BN-activation unit, squeeze-and-excitation and the inverted
residual. :mod:`polycepta.embedding.backbone` assembles them into the embedding network."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import torch
from torch import nn
from torch.nn import functional as F

# torchvision's values for this model (the checkpoint's BatchNorm statistics assume them).
_BN_EPS = 0.001
_BN_MOMENTUM = 0.01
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
