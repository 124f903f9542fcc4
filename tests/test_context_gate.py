"""The context-aware memory gate (ours): the gate reads the observation's context."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from polycepta.appearance.model import CONTEXT_WIDTH, Polycepta, PolyceptaConfig
from polycepta.appearance.states import AppearanceStateBank
from polycepta.tracking.observation import GATE_FEATURES

CONTEXT = PolyceptaConfig(memory="gated", memory_gate_inputs="context")


def _cell(seed: int = 0) -> Polycepta:
    torch.manual_seed(seed)
    return Polycepta(CONTEXT).eval()


def test_context_rides_in_the_state_row_after_the_memory():
    assert len(GATE_FEATURES) == CONTEXT_WIDTH
    assert CONTEXT.state_width == 24 + 576 + CONTEXT_WIDTH
    assert _cell().memory_gate.weight.shape == (1, 1 + CONTEXT_WIDTH)


def test_gate_reads_the_context_by_hand_and_zeros_are_the_agreement_gate():
    cell = _cell()
    with torch.no_grad():
        cell.memory_gate.weight.zero_()
        cell.memory_gate.weight[0, 0] = 2.0  # agreement
        cell.memory_gate.weight[0, 2] = -3.0  # coverage
        cell.memory_gate.bias.fill_(-1.0)
        memory = F.normalize(torch.randn(1, 576), dim=-1)
        x = memory * 5.0  # agreement 1
        context = torch.zeros(2, CONTEXT_WIDTH)
        context[1, 1] = 0.5  # half covered
        _, g = cell.remember(x.repeat(2, 1), torch.zeros(2, 24), memory.repeat(2, 1), context)
        _, g_none = cell.remember(x, torch.zeros(1, 24), memory)
    sigmoid = lambda v: 1 / (1 + math.exp(-v))  # noqa: E731
    assert g[:, 0].tolist() == pytest.approx([sigmoid(1.0), sigmoid(1.0 - 1.5)], rel=1e-5)
    assert float(g_none) == pytest.approx(sigmoid(1.0), rel=1e-5)


def test_bank_writes_the_context_before_the_step_and_keeps_it():
    cell = _cell()
    with torch.no_grad():
        cell.memory_gate.weight.zero_()
        cell.memory_gate.weight[0, 1] = -4.0  # 1 - score
        cell.memory_gate.bias.zero_()
    bank = AppearanceStateBank(cell, runtime="eager")
    assert bank.reads_context
    rng = np.random.default_rng(0)
    bank.add(np.array([1, 2]))
    bank.update(np.array([1, 2]), rng.normal(size=(2, 576)).astype(np.float32))
    context = np.zeros((2, CONTEXT_WIDTH), np.float32)
    context[1, 0] = 1.0  # track 2's detection scored 0
    bank.update(np.array([1, 2]), rng.normal(size=(2, 576)).astype(np.float32), context)
    gates = bank.last_memory_gate(np.array([1, 2]))
    np.testing.assert_allclose(gates, [0.5, 1 / (1 + math.exp(4.0))], rtol=1e-5)
    np.testing.assert_array_equal(bank.states(np.array([1, 2]))[:, -CONTEXT_WIDTH:], context)
    memory, has = bank.predict(np.array([1, 2]), np.array([1, 30]))  # the memory alone
    assert has.all() and memory.shape == (2, 576)
    np.testing.assert_array_equal(memory, bank.states(np.array([1, 2]))[:, 24:600])
    readout = AppearanceStateBank(cell, runtime="eager", read="readout")
    readout.add(np.array([3]))
    readout.update(np.array([3]), rng.normal(size=(1, 576)).astype(np.float32), context[:1])
    assert readout.predict(np.array([3]), np.array([5]))[0].shape == (1, 576)


def test_a_cue_whose_gate_hardly_moves_says_it_is_a_moving_average():
    from polycepta.appearance.equivalence import moving_average_equivalent
    from polycepta.tracking.cues import PolyceptaCue

    untrained = AppearanceStateBank(Polycepta(PolyceptaConfig(memory="gated")), runtime="eager")
    assert moving_average_equivalent(untrained) == pytest.approx(0.9)  # g = 0.1 everywhere
    with pytest.warns(UserWarning, match="moving average at momentum 0.90"):
        PolyceptaCue(None, untrained)
    cell = _cell()
    assert moving_average_equivalent(AppearanceStateBank(cell, runtime="eager")) is not None
    with torch.no_grad():
        cell.memory_gate.weight[0, 2] = -3.0  # coverage closes the gate
    assert moving_average_equivalent(AppearanceStateBank(cell, runtime="eager")) is None
    from polycepta.train.context_fit import cover_gate_cell

    # 0.047 for a clean crop, 0.0001 for a covered one: a small range, but no fixed rate.
    assert moving_average_equivalent(AppearanceStateBank(cover_gate_cell(Polycepta()))) is None
    from polycepta.appearance.checkpoint import load_polycepta

    shipped = AppearanceStateBank(load_polycepta(None)[0], runtime="eager")
    assert moving_average_equivalent(shipped) == pytest.approx(0.956, abs=0.002)  # 0.033-0.054
    paper = AppearanceStateBank(Polycepta(PolyceptaConfig()), runtime="eager")
    assert moving_average_equivalent(paper) is None  # no memory: the paper's estimate
    readout = AppearanceStateBank(Polycepta(PolyceptaConfig(memory="gated")), read="readout")
    assert moving_average_equivalent(readout) is None
