"""The fused deployment form of the step against the cell written as the paper's equations."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from polycepta.appearance.fused import FusedStep, vrr_spectra
from polycepta.appearance.model import Polycepta, PolyceptaConfig

SWITCHES = list(itertools.product((True, False), (True, False), (False, True), ("none", "gated")))
# The memory gate reading H_t as well as the agreement (memory_gate_inputs="state+agreement").
SWITCHES += [(True, True, False, "gated+state"), (False, False, False, "gated+state")]
# The context gate (memory_gate_inputs="context": the agreement and the observation's context).
SWITCHES += [(True, True, False, "gated+context"), (False, True, True, "gated+context")]
GATE_INPUTS = {"gated+state": "state+agreement", "gated+context": "context"}


def _perturbed_cell(seed: int, **config) -> Polycepta:
    """A cell away from its initialisation (identity estimate, Phi = 1, zero memory gate), so
    that every term of the step shows in its outputs."""
    torch.manual_seed(seed)
    cell = Polycepta(PolyceptaConfig(**config)).eval()
    with torch.no_grad():
        for parameter in cell.parameters():
            parameter.add_(0.2 * torch.randn_like(parameter))
    return cell


@pytest.mark.parametrize("use_vrr, use_update_gate, vrr_correlation, memory", SWITCHES)
def test_fused_step_matches_the_cell_for_every_switch(
    use_vrr, use_update_gate, vrr_correlation, memory
):
    gate_inputs = GATE_INPUTS.get(memory, "agreement")
    memory = memory.split("+")[0]
    cell = _perturbed_cell(
        1,
        use_vrr=use_vrr,
        use_update_gate=use_update_gate,
        vrr_correlation=vrr_correlation,
        memory=memory,
        memory_gate_inputs=gate_inputs,
    )
    gen = torch.Generator().manual_seed(2)
    x = torch.randn(9, 576, generator=gen)
    state = torch.randn(9, cell.config.state_width, generator=gen)
    if memory == "gated":
        state[:3, cell.d_state :] = 0.0  # new objects: an empty memory takes X whole
    with torch.no_grad():
        want = cell.step_with_gate(x, state)
        got = FusedStep(cell)(x, state)
    for name, a, b in zip(("x_hat", "state", "gate"), got, want, strict=True):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5, msg=name)
    if memory == "gated":
        torch.testing.assert_close(got[2][:3, -1], torch.ones(3))


def test_fused_step_follows_the_sequence_form_over_time():
    cell = _perturbed_cell(4, memory="gated")
    fused = FusedStep(cell)
    x = torch.randn(12, 5, 576, generator=torch.Generator().manual_seed(5))
    with torch.no_grad():
        want_hat, want_states = cell.forward_sequence(x)
        state = torch.zeros(5, cell.config.state_width)
        for t in range(len(x)):
            x_hat, state, _ = fused(x[t], state)
            # Twelve recursive steps through LayerNorms compound float32 rounding (one step
            # agrees to 1e-5 above; here a near-flat LayerNorm input lifts one step to 4e-5).
            torch.testing.assert_close(x_hat, want_hat[t], atol=1e-4, rtol=1e-4)
            torch.testing.assert_close(state, want_states[t], atol=1e-4, rtol=1e-4)


def test_vrr_spectra_give_the_circular_convolution_by_hand():
    """With Phi = 1 the interaction is the plain circular convolution of H and B_bar, written
    here as the sum over shifts; with the correlation switch, as the sum over H_a B_(j+a)."""
    d = 6
    rng = np.random.default_rng(0)
    h, b = rng.normal(size=(2, d))
    conv = np.array([sum(h[a] * b[(j - a) % d] for a in range(d)) for j in range(d)])
    corr = np.array([sum(h[a] * b[(j + a) % d] for a in range(d)) for j in range(d)])
    for correlation, want in ((False, conv), (True, corr)):
        cell = Polycepta(PolyceptaConfig(d_feature=8, d_state=d, vrr_correlation=correlation))
        to_h, to_b, back = (t.double().numpy() for t in vrr_spectra(cell))
        k2 = back.shape[0]
        hh, bb = h @ to_h, b @ to_b
        got = (hh[:k2] * bb[:k2] + hh[k2:] * bb[k2:]) @ back
        np.testing.assert_allclose(got, want, atol=1e-6)
