"""The real DFT over the state dimension as matrices (paper: Visual Relational Reasoning).

The cell's ``spectral="dft"`` form and the fused deployment step use them instead of
torch.fft: the same numbers, and a graph ONNX can hold without complex tensors.
"""

from __future__ import annotations

import math

import torch


def dft_matrices(d_state: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Real DFT of length d_s as matrices: rfft(x) = x @ cos - i x @ sin, and its inverse.

    Returns (cos (d_s, k), sin (d_s, k), inv_cos (k, d_s), inv_sin (k, d_s)) such that
    irfft(re + i im) = re @ inv_cos - im @ inv_sin, exactly as torch.fft.irfft (which ignores
    the imaginary part of the DC and Nyquist bins).
    """
    k = d_state // 2 + 1
    t = torch.arange(d_state, dtype=torch.float64)
    f = torch.arange(k, dtype=torch.float64)
    angle = 2 * math.pi * torch.outer(t, f) / d_state  # (d_s, k)
    cos, sin = torch.cos(angle), torch.sin(angle)
    # Hermitian weights: bins other than DC (and Nyquist for even d_s) stand for two.
    weight = torch.full((k,), 2.0, dtype=torch.float64)
    weight[0] = 1.0
    if d_state % 2 == 0:
        weight[-1] = 1.0
    inv_cos = (weight[:, None] * cos.T) / d_state  # (k, d_s)
    inv_sin = (weight[:, None] * sin.T) / d_state
    return cos.float(), sin.float(), inv_cos.float(), inv_sin.float()
