"""The HiPPO-LegS transition matrix (paper: Projection and Discretization; Gu et al., 2020)."""

from __future__ import annotations

import numpy as np
import torch


def hippo_legs(d_state: int) -> torch.Tensor:
    """HiPPO-LegS matrix A, (d_state, d_state) float32, lower triangular.

    A[i, k] = -sqrt(2i+1) sqrt(2k+1)  for i > k
    A[i, i] = -(i + 1)
    A[i, k] = 0                       for i < k

    The negative sign makes it the stable continuous-time transition the state-space
    literature uses (eigenvalues -1 .. -d_state).
    """
    if d_state < 1:
        raise ValueError(f"d_state must be >= 1, got {d_state}")
    root = np.sqrt(2.0 * np.arange(d_state) + 1.0)
    a = np.tril(np.outer(root, root), k=-1)
    a = a + np.diag(np.arange(1, d_state + 1, dtype=np.float64))
    return torch.from_numpy(-a).float()
