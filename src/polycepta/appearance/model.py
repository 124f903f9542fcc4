"""The Polycepta cell: a recursive, per-object appearance state (paper, Method sections).

Dimension glossary (as in mamba-minimal):
    n    objects advanced together (a batch of tracks)
    T    time steps (sequence form only)
    d_f  feature size of the backbone embedding (576 for MobileNetV3-small)
    d_s  appearance-state size (24)
    d_l  latent size of the relational features (6)
    k    number of real-FFT coefficients, floor(d_s / 2) + 1

One step maps the embedding of every object at time t and its previous appearance state to its
new state and to the estimate of its next appearance:

    step(x (n, d_f), h (n, w)) -> (x_hat (n, d_f), h (n, w))

where w = ``config.state_width``: d_s for the paper's cell; d_s + d_f with the appearance memory
(``memory="gated"``, our extension, not the paper's), whose state row is [H_t, M_t]; and
d_s + d_f + CONTEXT_WIDTH with the context gate, [H_t, M_t, c_t], c the context of the
observation the step takes in, written in by the caller (every runtime keeps two inputs).

Everything is batch-parallel over objects; the only loop is over time, in ``forward_sequence``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from polycepta.appearance.hippo import hippo_legs
from polycepta.appearance.spectral import dft_matrices

GATE_INPUTS = ("agreement", "state+agreement", "context")
CONTEXT_WIDTH = 7  # context columns the context gate reads (tracking.observation.GATE_FEATURES)


@dataclass(frozen=True)
class PolyceptaConfig:
    """Architecture of the Polycepta cell; defaults are the paper's."""

    d_feature: int = 576
    d_state: int = 24
    d_latent: int = 6
    # Ablation switches (paper, Table I): VRR on/off, and the U-gate on/off. Without the
    # gate the update is the plain additive one of prior SSMs: H = LN(psi + A_bar H).
    use_vrr: bool = True
    use_update_gate: bool = True
    # The paper's VRR text says "circular cross-correlation" while its equation multiplies the
    # two spectra (a circular convolution). The equation is the default; True conjugates F(H).
    vrr_correlation: bool = False
    # "fft": torch.fft (the paper's O(d_s log d_s) form). "dft": the same real DFT as two small
    # matrix products; identical numbers, and it exports to ONNX without complex tensors.
    spectral: str = "fft"
    # Start the estimate at the raw embedding (D = 1, W_proj = 0): with about a hundred training
    # identities the learned correction must earn its place against the free baseline X_hat = X_t.
    identity_init: bool = True
    # Euler discretisation is stable for dt < 2 / |lambda_max| = 2 / (d_s + 1); Mamba-style
    # log-uniform initial step sizes inside that range.
    dt_min: float = 1e-3
    dt_max: float = 5e-2
    # "none": the paper's cell. "gated" (ours, not the paper's): a full-width memory M of the
    # object's unit embeddings, M_t = g X_t + (1 - g) M_{t-1}, g in (0, 1) learned per object
    # (a blurred, occluded or badly boxed crop can be let in less). The step's estimate stays
    # the paper's; an object last seen k frames ago is expected to look like the readout
    # w_k X_hat + (1 - w_k) M (:meth:`Polycepta.read_memory`): the last crop is best one frame
    # ahead, the history 15-30 frames ahead (docs/results.md).
    memory: str = "none"
    # What the memory gate reads: "agreement" (cos(X_t, M_{t-1})), "state+agreement" (H_t too:
    # it froze the memory on MOT16-09 left out, docs/results.md) or "context" (the agreement
    # and the observation's context, polycepta.tracking.observation.gate_features).
    memory_gate_inputs: str = "agreement"
    # Initial memory gate: 0.1 is the moving average (momentum 0.9) the gate starts from.
    memory_gate_init: float = 0.1
    # Initial readout (r_0, r_1, r_2): w_1 = 0.95, falling with the gap, no agreement term.
    memory_readout_init: tuple[float, float, float] = (3.0, -1.0, 0.0)

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def state_width(self) -> int:
        """Width of one object's state row: H (d_s), then M (d_f) with the memory, then the
        observation's context (CONTEXT_WIDTH) with the context gate."""
        if self.memory != "gated":
            return self.d_state
        context = CONTEXT_WIDTH if self.memory_gate_inputs == "context" else 0
        return self.d_state + self.d_feature + context

    def __post_init__(self) -> None:
        if self.spectral not in ("fft", "dft"):
            raise ValueError(f"spectral must be 'fft' or 'dft', got {self.spectral!r}")
        if self.memory not in ("none", "gated"):
            raise ValueError(f"memory must be 'none' or 'gated', got {self.memory!r}")
        if self.memory_gate_inputs not in GATE_INPUTS:
            raise ValueError(
                f"memory_gate_inputs must be one of {GATE_INPUTS}, got {self.memory_gate_inputs!r}"
            )
        if not 0.0 < self.memory_gate_init < 1.0:
            raise ValueError(f"memory_gate_init must be in (0, 1), got {self.memory_gate_init}")
        if min(self.d_feature, self.d_state, self.d_latent) <= 0:
            raise ValueError("dimensions must be positive")


class Polycepta(nn.Module):
    """The Polycepta cell. Parameters are shared by all objects; states are per object."""

    # Switches are TorchScript constants, so a scripted cell compiles only the branches it uses.
    __constants__ = (
        "use_vrr", "use_update_gate", "vrr_correlation", "spectral_fft", "d_state", "use_memory",
        "gate_from_state", "gate_from_context", "d_feature", "d_context",
    )  # fmt: skip

    def __init__(self, config: PolyceptaConfig | None = None):
        super().__init__()
        config = config or PolyceptaConfig()
        self.config = config
        d_f, d_s, d_l = config.d_feature, config.d_state, config.d_latent
        k = d_s // 2 + 1
        self.d_state = d_s
        self.use_vrr = config.use_vrr
        self.use_update_gate = config.use_update_gate
        self.vrr_correlation = config.vrr_correlation
        self.spectral_fft = config.spectral == "fft"
        self.use_memory = config.memory == "gated"
        self.gate_from_state = config.memory_gate_inputs == "state+agreement"
        self.gate_from_context = config.memory_gate_inputs == "context"
        self.d_feature, self.d_context = d_f, CONTEXT_WIDTH

        # Projection and Discretization.
        self.norm_x = nn.LayerNorm(d_f)
        # [W_delta; W_B; W_C] stacked into one (3 d_s, d_f) layer: one matrix product per step
        # instead of three (the cell is dispatch-bound at tracking batch sizes).
        self.proj_dbc = nn.Linear(d_f, 3 * d_s)
        self.norm_b = nn.LayerNorm(d_s)
        self.register_buffer("a_hippo", hippo_legs(d_s))  # (d_s, d_s), fixed structure
        self.theta = nn.Parameter(torch.zeros(d_s))  # A_diag = exp(theta), learnable

        # Visual Relational Reasoning.
        self.phi_re = nn.Parameter(torch.ones(k))  # Phi = theta_re + i theta_im
        self.phi_im = nn.Parameter(torch.zeros(k))
        self.norm_i = nn.LayerNorm(d_s)
        self.proj_g = nn.Linear(d_s, d_s, bias=False)  # W_g
        self.norm_g = nn.LayerNorm(d_s)
        self.proj_in = nn.Linear(d_s, d_l)  # W_in, b_in
        self.norm_latent = nn.LayerNorm(d_l)
        self.proj_out = nn.Linear(d_l, d_s)  # W_out, b_out
        cos, sin, inv_cos, inv_sin = dft_matrices(d_s)
        self.register_buffer("dft_cos", cos)
        self.register_buffer("dft_sin", sin)
        self.register_buffer("idft_cos", inv_cos)
        self.register_buffer("idft_sin", inv_sin)

        # Object-Centric Appearance State Update.
        self.proj_k = nn.Linear(d_s, d_s, bias=False)  # W_K
        self.norm_psi = nn.LayerNorm(d_s)
        self.proj_u = nn.Linear(2 * d_s, d_s, bias=False)  # W_u
        self.norm_u = nn.LayerNorm(d_s)
        self.norm_h = nn.LayerNorm(d_s)

        # Appearance Estimation.
        self.norm_y = nn.LayerNorm(d_s)
        self.d_skip = nn.Parameter(torch.ones(d_f))  # D
        self.proj_x = nn.Linear(d_s, d_f, bias=False)  # W_proj

        # Appearance memory (ours): gate from cos(X_t, M_{t-1}) (and H_t). The paper's cell has
        # no such tensors (Identity), so its checkpoints and DDP's gradient checks stay as
        # they were.
        self.memory_gate: nn.Module = nn.Identity()
        if self.use_memory:
            extra = d_s if self.gate_from_state else CONTEXT_WIDTH if self.gate_from_context else 0
            self.memory_gate = nn.Linear(1 + extra, 1)
            init = config.memory_gate_init
            with torch.no_grad():
                self.memory_gate.weight.zero_()
                self.memory_gate.bias.fill_(math.log(init / (1 - init)))
            self.memory_readout = nn.Parameter(torch.tensor(config.memory_readout_init))  # r

        self._init_parameters(config)

    def _init_parameters(self, config: PolyceptaConfig) -> None:
        # Step sizes log-uniform in [dt_min, dt_max], through the inverse softplus (as Mamba).
        with torch.no_grad():
            u = torch.rand(config.d_state)
            dt = torch.exp(
                u * (math.log(config.dt_max) - math.log(config.dt_min)) + math.log(config.dt_min)
            )
            d_s = config.d_state
            self.proj_dbc.bias[:d_s].copy_(dt + torch.log(-torch.expm1(-dt)))  # b_delta
            self.proj_dbc.weight[:d_s].mul_(0.1)  # W_delta: start near the initial steps
            if config.identity_init:
                self.proj_x.weight.zero_()
                self.d_skip.fill_(1.0)

    # -- Projection and Discretization ------------------------------------------------------

    def project(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Input projections of embeddings of any leading shape (..., d_f).

        Returns delta (..., d_s), b_bar (..., d_s), c (..., d_s). Delta has one step size per
        object and per state dimension (as Mamba's per-channel step): each state component
        gets its own time scale, and A_bar = I + diag(delta) A is applied to a state as
        h + delta * (h A^T), which never builds the (n, d_s, d_s) per-object matrices.
        """
        z = self.norm_x(x)  # (..., d_f)
        pre_delta, pre_b, c = self.proj_dbc(z).split(self.d_state, dim=-1)  # (..., d_s) x 3
        delta = F.softplus(pre_delta)  # (..., d_s)
        b = self.norm_b(pre_b)  # (..., d_s)
        return delta, delta * b, c  # B_bar = delta * B

    def transition(self) -> torch.Tensor:
        """Continuous-time A = A_hippo - diag(exp(theta)), (d_s, d_s)."""
        return self.a_hippo - torch.diag(torch.exp(self.theta))

    # -- Visual Relational Reasoning ---------------------------------------------------------

    def _spectrum(self, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Real and imaginary parts of rfft over the state dimension, (n, k) each."""
        if self.spectral_fft:
            spec = torch.fft.rfft(v, dim=-1)
            return spec.real, spec.imag
        return v @ self.dft_cos, -(v @ self.dft_sin)

    def _inverse_spectrum(self, re: torch.Tensor, im: torch.Tensor) -> torch.Tensor:
        """irfft over the state dimension, (n, k) x 2 -> (n, d_s)."""
        if self.spectral_fft:
            return torch.fft.irfft(torch.complex(re, im), n=self.d_state, dim=-1)
        return re @ self.idft_cos - im @ self.idft_sin

    def relational_features(
        self, b_bar: torch.Tensor, h_prev: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """VRR: S_t from B_bar (n, d_s) and H_{t-1} (n, d_s). Returns (S (n, d_s), I (n, d_s))."""
        b_re, b_im = self._spectrum(b_bar)  # F(B_bar), (n, k)
        h_re, h_im = self._spectrum(h_prev)  # F(H_{t-1}), (n, k)
        if self.vrr_correlation:
            h_im = -h_im  # conj(F(H)): circular cross-correlation
        # F(I) = F(H) * F(B_bar) * Phi, complex products in real arithmetic.
        hb_re = h_re * b_re - h_im * b_im
        hb_im = h_re * b_im + h_im * b_re
        i_re = hb_re * self.phi_re - hb_im * self.phi_im
        i_im = hb_re * self.phi_im + hb_im * self.phi_re
        interaction = self.norm_i(self._inverse_spectrum(i_re, i_im))  # I_t, (n, d_s)
        # Cross Appearance Fusion: G_fused = iFFT(F(B_bar) + F(I) + F(H)).
        fused = self._inverse_spectrum(b_re + i_re + h_re, b_im + i_im + h_im)
        gate = torch.sigmoid(self.norm_g(self.proj_g(fused)))  # G, (n, d_s)
        latent = torch.tanh(self.norm_latent(self.proj_in(interaction)))  # (n, d_l)
        return gate * self.proj_out(latent), interaction  # S_t, I_t

    # -- Object-Centric Appearance State Update ---------------------------------------------

    def update_state(
        self, delta: torch.Tensor, b_bar: torch.Tensor, h_prev: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """H_t from the step sizes, B_bar and H_{t-1} (all (n, d_s)); returns (H_t, U_t)."""
        # A_bar H_{t-1} = H + delta * (A_hippo H - exp(theta) * H); the diagonal part is applied
        # element-wise, so A is never materialised per step.
        a_h = h_prev @ self.a_hippo.T - torch.exp(self.theta) * h_prev  # A H_{t-1}, (n, d_s)
        h_tilde = h_prev + delta * a_h
        if self.use_vrr:
            s, _ = self.relational_features(b_bar, h_prev)
            drive = b_bar + s
        else:
            drive = b_bar
        psi = torch.tanh(self.norm_psi(self.proj_k(drive)))  # (n, d_s)
        if self.use_update_gate:
            u = torch.sigmoid(self.norm_u(self.proj_u(torch.cat([h_prev, psi], dim=-1))))
            h = self.norm_h(u * psi + (1.0 - u) * h_tilde)
        else:
            u = torch.ones_like(psi)
            h = self.norm_h(psi + h_tilde)
        return h, u

    # -- Appearance Estimation ---------------------------------------------------------------

    def estimate(self, x: torch.Tensor, c: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """X_hat_{t+1} = D * X_t + W_proj LN(C * H_t); x (n, d_f), c and h (n, d_s)."""
        y = self.norm_y(c * h)  # (n, d_s)
        return self.d_skip * x + self.proj_x(y)  # (n, d_f)

    # -- Public forms ------------------------------------------------------------------------

    def remember(
        self, x: torch.Tensor, h: torch.Tensor, m_prev: torch.Tensor,
        context: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
        """Memory update (ours): x (n, d_f), H_t (n, d_s), M_{t-1} (n, d_f), for the context gate
        ``context`` (n, CONTEXT_WIDTH) (None: a clean observation) -> (M_t, g (n, 1)). An
        empty memory (a new object, M = 0) takes the observation whole (g = 1)."""
        # Squared norms and one dot product, multiply-and-sum, instead of normalised copies or
        # norm operators: the step is dispatch- and memory-bound at tracking sizes, and
        # onnxruntime's ReduceL2 is slower than both sums together (bench/bench_states.py).
        # 1e-24 = (1e-12)^2, F.normalize's floor (a literal: TorchScript cannot close over
        # module constants); the clamp also keeps an empty memory's gradient finite.
        xx = (x * x).sum(-1, keepdim=True)  # (n, 1)
        mm = (m_prev * m_prev).sum(-1, keepdim=True)  # (n, 1); 0: an empty memory
        xm = (x * m_prev).sum(-1, keepdim=True)
        inv_x = torch.rsqrt(xx.clamp_min(1e-24))  # 1 / max(|X|, 1e-12)
        agreement = xm * inv_x * torch.rsqrt(mm.clamp_min(1e-24))
        gate_input = agreement
        if self.gate_from_state:
            gate_input = torch.cat([h, agreement], dim=-1)
        if self.gate_from_context:
            if context is None:
                context = agreement.new_zeros(agreement.shape[0], self.d_context)
            gate_input = torch.cat([agreement, context], dim=-1)
        g = torch.sigmoid(self.memory_gate(gate_input))  # (n, 1)
        g = torch.maximum(g, (mm == 0).to(g.dtype))  # an empty memory takes X whole
        return (1.0 - g) * m_prev + (g * inv_x) * x, g

    def memory_step(
        self, x: torch.Tensor, h: torch.Tensor, state: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The memory part of a step: x (n, d_f), H_t (n, d_s), the step's input row (n, w) ->
        (the new row after H_t: [M_t] or [M_t, c_t] (n, w - d_s), g (n, 1))."""
        d_s, d_f = self.d_state, self.d_feature
        if self.gate_from_context:
            context = state[:, d_s + d_f :]
            memory, g = self.remember(x, h, state[:, d_s : d_s + d_f], context)
            return torch.cat([memory, context], dim=-1), g
        return self.remember(x, h, state[:, d_s:])

    def memory_parameters(self) -> list[nn.Parameter]:
        """The memory's gate and readout (empty for the paper's cell): fitted after the cell,
        with the cell frozen (:mod:`polycepta.train.memory_fit`)."""
        if not self.use_memory:
            return []
        return [*self.memory_gate.parameters(), self.memory_readout]

    def read_memory(
        self, x_hat: torch.Tensor, memory: torch.Tensor, gap: torch.Tensor
    ) -> torch.Tensor:
        """Expected appearance of objects last seen ``gap`` (..., ) frames ago (ours, not the
        paper's): x_hat (..., d_f) the step's estimate, memory (..., d_f) M_t -> (..., d_f).

        w_k X_hat + (1 - w_k) M with both as unit vectors, w_k = sigmoid(r_0 + r_1 log k +
        r_2 cos(X_hat, M)). Only for the memory cell."""
        x_unit = F.normalize(x_hat, dim=-1)
        m_unit = F.normalize(memory, dim=-1)
        r = self.memory_readout
        agreement = (x_unit * m_unit).sum(-1, keepdim=True)  # (..., 1)
        log_gap = torch.log(gap.to(x_hat.dtype).clamp_min(1.0)).unsqueeze(-1)
        w = torch.sigmoid(r[0] + r[1] * log_gap + r[2] * agreement)
        return w * x_unit + (1.0 - w) * m_unit

    @torch.jit.export
    def step_with_gate(
        self, x: torch.Tensor, state: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One step with the update gate: (x (n, d_f), state (n, w)) -> (x_hat (n, d_f),
        state (n, w), gate (n, d_s), or (n, d_s + 1) whose last column is the memory gate g)."""
        delta, b_bar, c = self.project(x)
        h_prev = state[:, : self.d_state]
        h_new, u = self.update_state(delta, b_bar, h_prev)
        if not self.use_memory:
            return self.estimate(x, c, h_new), h_new, u
        tail, g = self.memory_step(x, h_new, state)
        x_hat = self.estimate(x, c, h_new)
        return x_hat, torch.cat([h_new, tail], dim=-1), torch.cat([u, g], dim=-1)

    def step(self, x: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One time step for tracking: x (n, d_f), h (n, w) -> (x_hat (n, d_f), h (n, w))."""
        x_hat, h_new, _ = self.step_with_gate(x, h)
        return x_hat, h_new

    def forward(self, x: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.step(x, h)

    def forward_sequence(
        self,
        x: torch.Tensor,
        h0: torch.Tensor | None = None,
        reset: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The sequence form for training: x (T, n, d_f) -> (x_hat (T, n, d_f), h (T, n, w)).

        The input projections of all T steps are computed in one batched call; only the state
        recursion loops over time. ``h0`` (n, w) defaults to zeros (H_0 = 0, an empty memory).
        ``reset`` (T, n) bool zeroes a slot's state before step t: a new object took that slot.
        """
        steps, n, _ = x.shape
        delta, b_bar, c = self.project(x)  # (T, n, d_s) each
        state = x.new_zeros(n, self.config.state_width) if h0 is None else h0
        states = []
        for t in range(steps):
            if reset is not None:
                state = state * (~reset[t]).unsqueeze(-1).to(state.dtype)
            h, _ = self.update_state(delta[t], b_bar[t], state[:, : self.d_state])
            if self.use_memory:
                tail, _ = self.memory_step(x[t], h, state)
                state = torch.cat([h, tail], dim=-1)
            else:
                state = h
            states.append(state)
        h_all = torch.stack(states)  # (T, n, w)
        return self.estimate(x, c, h_all[..., : self.d_state]), h_all
