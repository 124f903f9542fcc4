"""The Polycepta step rewritten for deployment with fewer, larger operators (same numbers).

The cell (:mod:`polycepta.appearance.model`) is written as the paper's equations. At tracking
batch sizes its step is bound by operator dispatch and by passes over (n, d_f) tensors, not
by arithmetic, so the exported step folds what the equations keep apart:

- VRR (paper, Visual Relational Reasoning): F(I) = F(H) F(B_bar) Phi as three real matrix
  products (:func:`vrr_spectra`: the real DFT with Phi folded in, and its inverse) and three
  element-wise operations, instead of four spectra, the complex products and two inverses.
- Cross Appearance Fusion iFFT(F(B_bar) + F(I) + F(H)) is B_bar + I + H (the transform is
  linear and irfft inverts rfft for real signals).
- A_bar H = H + delta * (H A^T), A = A_hippo - diag(exp(theta)), with A^T precomputed.

The memory update (ours) is the cell's own :meth:`Polycepta.remember`, already written for it.

Every switch of :class:`PolyceptaConfig` is honoured; parity with the eager cell is tested to
1e-5 (tests/test_fused_step.py). Dimension names as in the model's glossary.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from polycepta.appearance.model import Polycepta
from polycepta.appearance.spectral import dft_matrices


def vrr_spectra(cell: Polycepta) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """VRR as three real matrices: (to_h (d_s, 4k), to_b (d_s, 2k), back (2k, d_s)).

    H @ to_h = [Re F(H), Re F(H), Im F(H), Im F(H)] (each (n, k)), B_bar @ to_b = [Re, Im] of
    F(B_bar) Phi, and then F(I) = [Re H, Re H] * F(B_bar) Phi + [Im H, Im H] * [-Im, Re] of it, so
    I = [Re F(I), Im F(I)] @ back: three products and three element-wise operations."""
    cos, sin, inv_cos, inv_sin = (t.double() for t in dft_matrices(cell.d_state))
    with torch.no_grad():
        phi_re, phi_im = cell.phi_re.double(), cell.phi_im.double()
    im_sign = 1.0 if cell.vrr_correlation else -1.0  # conj(F(H)) for the correlation
    h_re, h_im = cos, im_sign * sin  # F(H) = H cos - i H sin
    b_re, b_im = cos, -sin
    bp_re = b_re * phi_re - b_im * phi_im  # F(B_bar) Phi, as matrices acting on B_bar
    bp_im = b_re * phi_im + b_im * phi_re
    to_h = torch.cat([h_re, h_re, h_im, h_im], dim=1)
    to_b = torch.cat([bp_re, bp_im, -bp_im, bp_re], dim=1)
    back = torch.cat([inv_cos, -inv_sin], dim=0)
    return to_h.float(), to_b.float(), back.float()


class FusedStep(nn.Module):
    """forward(x (n, d_f), state (n, w)) -> (x_hat (n, d_f), state (n, w), gate (n, d_s[+1])),
    the outputs of :meth:`Polycepta.step_with_gate`, from a cell in eval mode (its parameters
    are read once; a cell trained further needs a new FusedStep)."""

    def __init__(self, cell: Polycepta):
        super().__init__()
        self.cell = cell.eval()
        with torch.no_grad():
            transition_t = (cell.a_hippo - torch.diag(torch.exp(cell.theta))).T.contiguous()
        self.register_buffer("transition_t", transition_t)  # A^T, (d_s, d_s)
        to_h, to_b, back = vrr_spectra(cell)
        self.register_buffer("to_h", to_h)
        self.register_buffer("to_b", to_b)
        self.register_buffer("back", back)
        # With the correlation, the fusion's F(H) is conj(F(H)) too: iFFT of it is H reversed.
        reverse = (-torch.arange(cell.d_state)) % cell.d_state
        self.register_buffer("h_reversed", torch.eye(cell.d_state)[reverse].T.contiguous())

    def _relational(self, b_bar: torch.Tensor, h_prev: torch.Tensor) -> torch.Tensor:
        """S_t (n, d_s) from B_bar and H_{t-1} (n, d_s)."""
        cell = self.cell
        k2 = self.back.shape[0]  # 2k
        h_re2, h_im2 = (h_prev @ self.to_h).split(k2, dim=-1)  # (n, 2k) each
        bp, bp_rotated = (b_bar @ self.to_b).split(k2, dim=-1)  # (n, 2k) each
        interaction_raw = (h_re2 * bp + h_im2 * bp_rotated) @ self.back  # (n, d_s)
        h_fused = h_prev @ self.h_reversed if self.cell.vrr_correlation else h_prev
        fused = b_bar + interaction_raw + h_fused
        gate = torch.sigmoid(cell.norm_g(cell.proj_g(fused)))
        latent = torch.tanh(cell.norm_latent(cell.proj_in(cell.norm_i(interaction_raw))))
        return gate * cell.proj_out(latent)

    def _update(
        self, delta: torch.Tensor, b_bar: torch.Tensor, h_prev: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        cell = self.cell
        h_tilde = h_prev + delta * (h_prev @ self.transition_t)
        drive = b_bar + self._relational(b_bar, h_prev) if self.cell.use_vrr else b_bar
        psi = torch.tanh(cell.norm_psi(cell.proj_k(drive)))
        if not self.cell.use_update_gate:
            return cell.norm_h(psi + h_tilde), torch.ones_like(psi)
        u = torch.sigmoid(cell.norm_u(cell.proj_u(torch.cat([h_prev, psi], dim=-1))))
        return cell.norm_h(h_tilde + u * (psi - h_tilde)), u

    def forward(
        self, x: torch.Tensor, state: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        cell = self.cell
        pre_delta, pre_b, c = cell.proj_dbc(cell.norm_x(x)).split(self.cell.d_state, dim=-1)
        delta = F.softplus(pre_delta)  # (n, d_s)
        b_bar = delta * cell.norm_b(pre_b)
        h_prev = state[:, : self.cell.d_state] if self.cell.use_memory else state
        h_new, u = self._update(delta, b_bar, h_prev)
        x_hat = cell.d_skip * x + cell.proj_x(cell.norm_y(c * h_new))  # (n, d_f)
        if not self.cell.use_memory:
            return x_hat, h_new, u
        tail, g = cell.memory_step(x, h_new, state)
        return x_hat, torch.cat([h_new, tail], dim=-1), torch.cat([u, g], dim=-1)
