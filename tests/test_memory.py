"""The learned appearance memory (our extension of the cell, ``memory="gated"``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from polycepta.appearance.export import check_onnx, export_onnx, script_step
from polycepta.appearance.model import Polycepta, PolyceptaConfig
from polycepta.appearance.states import AppearanceStateBank

MEMORY = PolyceptaConfig(memory="gated")


def _cell(config=MEMORY, seed=0):
    torch.manual_seed(seed)
    return Polycepta(config).eval()


def test_state_row_is_h_then_memory():
    assert PolyceptaConfig().state_width == 24
    assert MEMORY.state_width == 24 + 576
    with pytest.raises(ValueError, match="memory"):
        PolyceptaConfig(memory="lstm")


def test_untrained_memory_is_the_moving_average_of_unit_embeddings():
    cell = _cell()
    x = torch.randn(6, 3, 576)
    with torch.no_grad():
        x_hat, states = cell.forward_sequence(x)
    ema = F.normalize(x[0], dim=-1)  # an empty memory takes the first crop whole
    for t in range(1, 6):
        ema = 0.1 * F.normalize(x[t], dim=-1) + 0.9 * ema
    torch.testing.assert_close(x_hat[-1], ema)  # identity init: D = 1, W_proj = 0
    torch.testing.assert_close(states[-1, :, 24:], ema)


def test_step_matches_sequence_form_and_resets_clear_the_memory():
    cell = _cell()
    with torch.no_grad():
        cell.memory_gate.weight.normal_()  # a gate that depends on H and the agreement
        cell.proj_x.weight.normal_(std=0.01)
        x = torch.randn(5, 4, 576)
        reset = torch.zeros(5, 4, dtype=torch.bool)
        reset[3, 1] = True
        x_hat, states = cell.forward_sequence(x, reset=reset)
        state = torch.zeros(4, MEMORY.state_width)
        for t in range(5):
            state = state * (~reset[t]).unsqueeze(-1).float()
            step_hat, state = cell.step(x[t], state)
            torch.testing.assert_close(step_hat, x_hat[t], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(states[3, 1, 24:], F.normalize(x[3, 1], dim=-1))


def test_gate_rises_when_the_crop_agrees_with_the_memory():
    cell = _cell()
    with torch.no_grad():
        cell.memory_gate.weight.zero_()
        cell.memory_gate.weight[0, -1] = 4.0  # weight of cos(X_t, M_{t-1})
        memory = F.normalize(torch.randn(1, 576), dim=-1)
        state = torch.cat([torch.zeros(2, 24), memory.repeat(2, 1)], dim=1)
        x = torch.cat([memory * 3.0, -memory])  # agreeing, then opposite crop
        _, _, gates = cell.step_with_gate(x, state)
    g = gates[:, -1]
    assert g[0] > 0.5 > g[1]
    assert float(g[0]) == pytest.approx(float(torch.sigmoid(torch.tensor(4.0 - 2.1972))), 1e-3)


def test_scripted_and_onnx_steps_agree_with_eager(tmp_path):
    cell = _cell()
    with torch.no_grad():
        cell.memory_gate.weight.normal_()
    x = torch.randn(3, 576)
    state = torch.randn(3, MEMORY.state_width)
    with torch.no_grad():
        want = cell.step(x, state)
        got = script_step(cell)(x, state)
    for a, b in zip(got, want, strict=True):
        torch.testing.assert_close(a, b)
    pytest.importorskip("onnxruntime")
    path = export_onnx(cell, tmp_path / "memory.onnx")
    assert check_onnx(cell, path) < 1e-4


def test_bank_keeps_the_memory_and_reports_its_gate():
    bank = AppearanceStateBank(_cell())
    bank.add(np.array([7, 9]))
    rng = np.random.default_rng(0)
    first = rng.normal(size=(2, 576)).astype(np.float32)
    bank.update(np.array([7, 9]), first)
    np.testing.assert_allclose(bank.last_memory_gate(np.array([7, 9])), 1.0)  # empty memory
    bank.update(np.array([9]), rng.normal(size=(1, 576)).astype(np.float32))
    assert bank.last_memory_gate(np.array([9]))[0] == pytest.approx(0.1, abs=1e-6)
    assert bank.states(np.array([7])).shape == (1, 600)
    unit = first[0] / np.linalg.norm(first[0])
    np.testing.assert_allclose(bank.states(np.array([7]))[0, 24:], unit, atol=1e-6)
    paper = AppearanceStateBank(_cell(PolyceptaConfig()))
    paper.add(np.array([1]))
    paper.update(np.array([1]), first[:1])
    assert np.isnan(paper.last_memory_gate(np.array([1]))[0])
