"""The conventional frame-wise ReID baseline (paper: Qualitative Appearance-State Evolution):
an embedding trained with the contrastive loss L_f on consecutive appearances of the same
objects and used frame by frame. By default it is a learned linear map on the frozen
MobileNetV3-small embedding (identity-initialised), the same frozen-backbone setting in which
Polycepta is trained, so comparisons between the two are like for like.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class ReidHeadConfig:
    d_feature: int = 576

    def to_dict(self) -> dict:
        return asdict(self)


class ReidHead(nn.Module):
    """x (n, d_f) -> ReID embedding (n, d_f)."""

    def __init__(self, config: ReidHeadConfig | None = None):
        super().__init__()
        self.config = config or ReidHeadConfig()
        d = self.config.d_feature
        self.proj = nn.Linear(d, d)
        with torch.no_grad():  # start at the raw embedding, as Polycepta does
            self.proj.weight.copy_(torch.eye(d))
            self.proj.bias.zero_()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(x)
