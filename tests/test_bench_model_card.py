"""bench/make_default_model.py's words on the fitted memory gate in the model card."""

from __future__ import annotations

import math

import pytest
import torch

from conftest import import_bench
from polycepta.appearance.checkpoint import save_checkpoint
from polycepta.appearance.model import Polycepta, PolyceptaConfig


@pytest.fixture(scope="module")
def maker():
    yield from import_bench("make_default_model")


def _saved(tmp_path, gate_inputs: str, weight: float, bias: float):
    cell = Polycepta(PolyceptaConfig(memory="gated", memory_gate_inputs=gate_inputs))
    with torch.no_grad():
        cell.memory_gate.weight[0, -1] = weight  # the agreement's weight
        cell.memory_gate.bias.fill_(bias)
    return save_checkpoint(tmp_path / f"{gate_inputs}.pt", cell)


def test_gate_words_give_the_gate_at_both_ends_and_its_momentum(maker, tmp_path):
    low, high = 1 / (1 + math.exp(3.0)), 1 / (1 + math.exp(1.0))  # sigmoid(-3), sigmoid(-1)
    words = maker._gate_words(_saved(tmp_path, "agreement", 2.0, -3.0))
    assert f"weight {low:.3f} at agreement 0 and {high:.3f} at agreement 1" in words
    assert f"momentum {1 - (low + high) / 2:.2f}" in words  # 0.83
    # A gate that also reads the state has no single range over agreement: no words.
    assert maker._gate_words(_saved(tmp_path, "state+agreement", 2.0, -3.0)) == ""
