"""The Polycepta cell against independent NumPy computations of each of the paper's equations."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from polycepta.appearance.hippo import hippo_legs
from polycepta.appearance.model import Polycepta, PolyceptaConfig

TINY = PolyceptaConfig(d_feature=10, d_state=6, d_latent=2)


def _randomised(config: PolyceptaConfig, seed: int = 0) -> Polycepta:
    """A cell whose every parameter (LayerNorm affines and D, W_proj included) is random."""
    torch.manual_seed(seed)
    model = Polycepta(config)
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(torch.randn_like(p) * 0.5 + (1.0 if p.dim() == 1 else 0.0))
    return model.double().eval()


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().numpy().astype(np.float64)


def _layer_norm(v, weight, bias, eps=1e-5):
    mean = v.mean(-1, keepdims=True)
    var = ((v - mean) ** 2).mean(-1, keepdims=True)
    return (v - mean) / np.sqrt(var + eps) * weight + bias


def _ln(module, v):
    return _layer_norm(v, _np(module.weight), _np(module.bias), module.eps)


def _sigmoid(v):
    return 1.0 / (1.0 + np.exp(-v))


def _softplus(v):
    return np.log1p(np.exp(v))


def _circular_convolution(h, b):
    """out[k] = sum_j h[j] b[(k - j) mod d], by loops."""
    n, d = h.shape
    out = np.zeros((n, d))
    for i in range(n):
        for k in range(d):
            out[i, k] = sum(h[i, j] * b[i, (k - j) % d] for j in range(d))
    return out


def _circular_correlation(h, b):
    """out[k] = sum_j h[j] b[(k + j) mod d], by loops."""
    n, d = h.shape
    out = np.zeros((n, d))
    for i in range(n):
        for k in range(d):
            out[i, k] = sum(h[i, j] * b[i, (k + j) % d] for j in range(d))
    return out


def _reference_step(m: Polycepta, x: np.ndarray, h_prev: np.ndarray):
    """The paper's equations written out in NumPy from the model's parameters."""
    cfg = m.config
    d_s = cfg.d_state
    # Projection and Discretization.
    z = _ln(m.norm_x, x)
    w, bias = _np(m.proj_dbc.weight), _np(m.proj_dbc.bias)
    w_delta, w_b, w_c = w[:d_s], w[d_s : 2 * d_s], w[2 * d_s :]
    b_delta, b_b, b_c = bias[:d_s], bias[d_s : 2 * d_s], bias[2 * d_s :]
    delta = _softplus(z @ w_delta.T + b_delta)
    b = _ln(m.norm_b, z @ w_b.T + b_b)
    c = z @ w_c.T + b_c
    a = _np(m.a_hippo) - np.diag(np.exp(_np(m.theta)))
    b_bar = delta * b
    # A_bar = I + diag(delta) A, applied per object.
    h_tilde = np.stack([(np.eye(d_s) + np.diag(delta[i]) @ a) @ h_prev[i] for i in range(len(x))])
    # Visual Relational Reasoning.
    if cfg.use_vrr:
        phi = _np(m.phi_re) + 1j * _np(m.phi_im)
        f_b = np.fft.rfft(b_bar, axis=-1)
        f_h = np.fft.rfft(h_prev, axis=-1)
        if cfg.vrr_correlation:
            f_h = np.conj(f_h)
        f_i = f_h * f_b * phi
        interaction = _ln(m.norm_i, np.fft.irfft(f_i, n=d_s, axis=-1))
        g_fused = np.fft.irfft(f_b + f_i + f_h, n=d_s, axis=-1)
        gate = _sigmoid(_ln(m.norm_g, g_fused @ _np(m.proj_g.weight).T))
        latent = np.tanh(
            _ln(m.norm_latent, interaction @ _np(m.proj_in.weight).T + _np(m.proj_in.bias))
        )
        s = gate * (latent @ _np(m.proj_out.weight).T + _np(m.proj_out.bias))
    else:
        s = np.zeros_like(b_bar)
    # Object-Centric Appearance State Update.
    psi = np.tanh(_ln(m.norm_psi, (b_bar + s) @ _np(m.proj_k.weight).T))
    if cfg.use_update_gate:
        u = _sigmoid(_ln(m.norm_u, np.concatenate([h_prev, psi], axis=-1) @ _np(m.proj_u.weight).T))
        h = _ln(m.norm_h, u * psi + (1 - u) * h_tilde)
    else:
        h = _ln(m.norm_h, psi + h_tilde)
    # Appearance Estimation.
    y = _ln(m.norm_y, c * h)
    x_hat = _np(m.d_skip) * x + y @ _np(m.proj_x.weight).T
    return x_hat, h


def test_hippo_legs_by_hand():
    r3, r5 = math.sqrt(3), math.sqrt(5)
    want = -np.array([[1, 0, 0], [r3, 2, 0], [r5, r5 * r3, 3]])
    np.testing.assert_allclose(hippo_legs(3).numpy(), want, rtol=1e-6)
    assert np.allclose(np.linalg.eigvals(hippo_legs(24).numpy()).real, -np.arange(1, 25)[::-1])


@pytest.mark.parametrize(
    "switches",
    [
        {},
        {"use_vrr": False},
        {"use_update_gate": False},
        {"use_vrr": False, "use_update_gate": False},
        {"vrr_correlation": True},
        {"spectral": "dft"},
        {"spectral": "dft", "vrr_correlation": True},
    ],
)
def test_step_matches_numpy_equations(switches):
    model = _randomised(dataclasses.replace(TINY, **switches))
    rng = np.random.default_rng(1)
    x = rng.normal(size=(5, TINY.d_feature))
    h = rng.normal(size=(5, TINY.d_state))
    want_x, want_h = _reference_step(model, x, h)
    got_x, got_h = model.step(torch.from_numpy(x), torch.from_numpy(h))
    atol = 1e-9 if model.config.spectral == "fft" else 1e-5  # float32 DFT matrices
    np.testing.assert_allclose(_np(got_h), want_h, atol=atol)
    np.testing.assert_allclose(_np(got_x), want_x, atol=atol)


@pytest.mark.parametrize("d_state", [5, 6])
@pytest.mark.parametrize("spectral", ["fft", "dft"])
@pytest.mark.parametrize("correlation", [False, True])
def test_vrr_interaction_is_circular_convolution_or_correlation(d_state, spectral, correlation):
    cfg = PolyceptaConfig(
        d_feature=8, d_state=d_state, d_latent=2, spectral=spectral, vrr_correlation=correlation
    )
    model = Polycepta(cfg).double()  # Phi = 1 and identity LayerNorm affines at initialisation
    rng = np.random.default_rng(2)
    b, h = rng.normal(size=(3, d_state)), rng.normal(size=(3, d_state))
    _, interaction = model.relational_features(torch.from_numpy(b), torch.from_numpy(h))
    loops = _circular_correlation(h, b) if correlation else _circular_convolution(h, b)
    # The DFT matrices are stored in float32, so that path is exact to float32 precision.
    atol = 1e-9 if spectral == "fft" else 1e-6
    np.testing.assert_allclose(_np(interaction), _layer_norm(loops, 1.0, 0.0), atol=atol)


def test_identity_init_estimates_the_raw_embedding():
    model = Polycepta().eval()
    x = torch.randn(4, 576)
    x_hat, h = model.step(x, torch.zeros(4, 24))
    assert torch.equal(x_hat, x)
    assert h.abs().sum() > 0


def test_sequence_form_equals_repeated_step():
    model = _randomised(TINY, seed=3)
    torch.manual_seed(4)
    x = torch.randn(7, 4, TINY.d_feature, dtype=torch.float64)
    reset = torch.zeros(7, 4, dtype=torch.bool)
    reset[3, 1] = reset[5, 2] = True
    x_hat_seq, h_seq = model.forward_sequence(x, reset=reset)
    h = torch.zeros(4, TINY.d_state, dtype=torch.float64)
    for t in range(7):
        h = torch.where(reset[t].unsqueeze(-1), torch.zeros_like(h), h)
        x_hat, h = model.step(x[t], h)
        torch.testing.assert_close(x_hat_seq[t], x_hat, atol=1e-10, rtol=0)
        torch.testing.assert_close(h_seq[t], h, atol=1e-10, rtol=0)


def test_objects_are_independent():
    model = _randomised(TINY, seed=5)
    x = torch.randn(6, TINY.d_feature, dtype=torch.float64)
    h = torch.randn(6, TINY.d_state, dtype=torch.float64)
    both = model.step(x, h)
    alone = model.step(x[2:3], h[2:3])
    torch.testing.assert_close(both[0][2:3], alone[0])
    torch.testing.assert_close(both[1][2:3], alone[1])


def test_without_gate_u_is_one():
    model = _randomised(dataclasses.replace(TINY, use_update_gate=False))
    _, _, u = model.step_with_gate(
        torch.randn(3, TINY.d_feature, dtype=torch.float64),
        torch.randn(3, TINY.d_state, dtype=torch.float64),
    )
    assert torch.equal(u, torch.ones_like(u))


def test_gradients_reach_every_parameter():
    model = Polycepta(PolyceptaConfig(d_feature=16, d_state=6, d_latent=2, identity_init=False))
    x = torch.randn(5, 3, 16)
    x_hat, h = model.forward_sequence(x)
    (x_hat.square().mean() + h[1:].square().mean()).backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or p.grad.abs().sum() == 0]
    assert missing == []


def test_bad_config_is_refused():
    with pytest.raises(ValueError):
        PolyceptaConfig(spectral="wavelet")
    with pytest.raises(ValueError):
        PolyceptaConfig(d_latent=0)
