"""The training objective (paper: Contrastive and Orthogonality-Guided Learning)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F


def contrastive_loss(
    estimate: torch.Tensor, target: torch.Tensor, tau_f: float, symmetric: bool = False
) -> torch.Tensor:
    """L_f: cross-entropy over the (n, n) cosine similarities of estimates X_hat (n, d_f) and
    true next appearances X (n, d_f), scaled by 1 / tau_f; the diagonal is the same object.

    ``symmetric`` also adds the cross-entropy over columns (each true appearance against all
    estimates), which is how appearance-only association picks a track for a detection.
    """
    logits = F.normalize(estimate, dim=-1) @ F.normalize(target, dim=-1).T / tau_f  # (n, n)
    labels = torch.arange(len(logits), device=logits.device)
    loss = F.cross_entropy(logits, labels)
    if symmetric:
        loss = 0.5 * (loss + F.cross_entropy(logits.T, labels))
    return loss


def orthogonality_loss(states: torch.Tensor, tau_h: float) -> torch.Tensor:
    """L_orth = (1/N) || (H H^T / tau_h) * (1 1^T - I) ||_F over appearance states H (N, d_s)."""
    n = len(states)
    similarity = states @ states.T / tau_h  # (N, N)
    off_diagonal = similarity * (1.0 - torch.eye(n, device=states.device, dtype=states.dtype))
    return torch.linalg.matrix_norm(off_diagonal, ord="fro") / n


def prediction_loss(estimate: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """L_p = mean(1 - cos(X_hat, X)) over estimates (n, d_f) and true next appearances (n, d_f).

    Not in the paper. L_f only ranks each estimate among the batch, and on our data it buys
    margin by moving the estimate away from the true appearance (the mean similarity falls
    below the raw embedding's); L_p keeps the estimate a prediction of the appearance itself.
    """
    return (1.0 - F.cosine_similarity(estimate, target, dim=-1)).mean()


@dataclass
class LossBalancer:
    """L_total = L_f / (mu_f + eps) + L_orth / (mu_orth + eps), each mu an exponential moving
    average of its loss (alpha = 0.99), so neither term needs a hand-tuned weight."""

    alpha: float = 0.99
    eps: float = 1e-8
    mu_f: float | None = None
    mu_orth: float | None = None
    mu_pred: float | None = None

    def _ema(self, mu: float | None, value: float) -> float:
        return value if mu is None else self.alpha * mu + (1.0 - self.alpha) * value

    def __call__(
        self,
        loss_f: torch.Tensor,
        loss_orth: torch.Tensor | None,
        loss_pred: torch.Tensor | None = None,
        pred_weight: float = 1.0,
    ) -> torch.Tensor:
        self.mu_f = self._ema(self.mu_f, float(loss_f.detach()))
        total = loss_f / (self.mu_f + self.eps)
        if loss_orth is not None:
            self.mu_orth = self._ema(self.mu_orth, float(loss_orth.detach()))
            total = total + loss_orth / (self.mu_orth + self.eps)
        if loss_pred is not None:
            # Balanced like the others, then weighted: pred_weight 1 gives it L_f's pull.
            self.mu_pred = self._ema(self.mu_pred, float(loss_pred.detach()))
            total = total + pred_weight * loss_pred / (self.mu_pred + self.eps)
        return total
