"""The learned appearance memory (our extension of the cell, ``memory="gated"``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from polycepta.appearance.cells import with_memory, without_memory
from polycepta.appearance.export import check_onnx, export_onnx, script_step
from polycepta.appearance.model import Polycepta, PolyceptaConfig
from polycepta.appearance.states import AppearanceStateBank
from polycepta.data.sequences import ObjectSequence
from polycepta.train.memory_fit import (
    MemoryFitConfig,
    fit_memory,
    memory_estimates,
    memory_report,
)

MEMORY = PolyceptaConfig(memory="gated")


def _cell(config=MEMORY, seed=0):
    torch.manual_seed(seed)
    return Polycepta(config).eval()


def test_state_row_is_h_then_memory():
    assert PolyceptaConfig().state_width == 24
    assert MEMORY.state_width == 24 + 576
    with pytest.raises(ValueError, match="memory"):
        PolyceptaConfig(memory="lstm")


def test_untrained_memory_is_the_moving_average_and_the_estimate_the_papers():
    cell = _cell()
    x = torch.randn(6, 3, 576)
    with torch.no_grad():
        x_hat, states = cell.forward_sequence(x)
        paper_hat, _ = without_memory(cell).forward_sequence(x)
    ema = F.normalize(x[0], dim=-1)  # an empty memory takes the first crop whole
    for t in range(1, 6):
        ema = 0.1 * F.normalize(x[t], dim=-1) + 0.9 * ema
    torch.testing.assert_close(states[-1, :, 24:], ema)
    torch.testing.assert_close(x_hat, paper_hat)  # the step's estimate is the paper's
    torch.testing.assert_close(x_hat[-1], x[-1])  # identity init: D = 1, W_proj = 0


def test_readout_mixes_estimate_and_memory_by_gap():
    cell = _cell()
    x_hat = torch.tensor([[3.0, 0.0, *[0.0] * 574]])
    memory = torch.tensor([[0.0, 0.5, *[0.0] * 574]])
    with torch.no_grad():
        cell.memory_readout.copy_(torch.tensor([2.0, -1.0, 0.5]))
        for gap in (1.0, 15.0):
            got = cell.read_memory(x_hat, memory, torch.tensor([gap]))
            w = 1 / (1 + math.exp(-(2.0 - math.log(gap) + 0.5 * 0.0)))  # cos = 0: orthogonal
            torch.testing.assert_close(got[0, :2], torch.tensor([w, 1 - w]))
    assert w < 0.5  # 15 frames on, the memory dominates


def test_fit_memory_lowers_the_loss_and_keeps_the_cell(tmp_path):
    objects = _crossing_objects()
    cell = _cell()
    before = {k: v.clone() for k, v in cell.state_dict().items()}
    losses = fit_memory(cell, objects, MemoryFitConfig(gaps=(1, 4), steps=15), progress=False)
    assert losses[-1] < losses[0]
    for name, value in cell.state_dict().items():
        if not name.startswith("memory_"):
            torch.testing.assert_close(value, before[name])  # frozen
    assert not torch.equal(cell.memory_readout, before["memory_readout"])
    report = memory_report(cell, objects, (1, 4))
    assert report["gap4"]["pairs"] > 0


def _crossing_objects():
    """Two objects of noisy, distinct appearance (orthogonal means) seen together for 12
    frames; every third crop of each is its neighbour's appearance (an occlusion)."""
    rng = np.random.default_rng(0)
    means = np.eye(576, dtype=np.float32)[:2] * 5.0
    objects = []
    for i in range(2):
        emb = means[i] + rng.normal(0, 1.0, (12, 576)).astype(np.float32)
        emb[::3] = means[1 - i] + rng.normal(0, 1.0, (4, 576)).astype(np.float32)
        objects.append(
            ObjectSequence(scene="s", track_id=i + 1, frames=np.arange(1, 13), embeddings=emb)
        )
    return objects


@pytest.mark.parametrize("gate_inputs", ["agreement", "state+agreement", "context"])
def test_step_matches_sequence_form_and_resets_clear_the_memory(gate_inputs):
    cell = _cell(PolyceptaConfig(memory="gated", memory_gate_inputs=gate_inputs))
    with torch.no_grad():
        cell.memory_gate.weight.normal_()  # a gate that depends on its inputs
        cell.proj_x.weight.normal_(std=0.01)
        x = torch.randn(5, 4, 576)
        reset = torch.zeros(5, 4, dtype=torch.bool)
        reset[3, 1] = True
        x_hat, states = cell.forward_sequence(x, reset=reset)
        state = torch.zeros(4, cell.config.state_width)
        for t in range(5):
            state = state * (~reset[t]).unsqueeze(-1).float()
            step_hat, state = cell.step(x[t], state)
            torch.testing.assert_close(step_hat, x_hat[t], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(states[3, 1, 24:600], F.normalize(x[3, 1], dim=-1))


def test_default_gate_reads_the_agreement_alone_and_the_state_gate_reads_h():
    cell = _cell()
    assert cell.memory_gate.weight.shape == (1, 1)
    with torch.no_grad():
        cell.memory_gate.weight.fill_(2.0)
        cell.memory_gate.bias.fill_(-1.0)
        x = torch.tensor([[1.0, 1.0, *[0.0] * 574]])
        memory = torch.tensor([[1.0, 0.0, *[0.0] * 574]])
        for h in (torch.zeros(1, 24), torch.ones(1, 24)):  # H has no say
            _, g = cell.remember(x, h, memory)
            assert float(g) == pytest.approx(1 / (1 + math.exp(-(2.0 / math.sqrt(2) - 1.0))))
    with_state = _cell(PolyceptaConfig(memory="gated", memory_gate_inputs="state+agreement"))
    assert with_state.memory_gate.weight.shape == (1, 25)
    with torch.no_grad():
        with_state.memory_gate.weight.zero_()
        with_state.memory_gate.weight[0, 0] = 1.0  # H's first component
        with_state.memory_gate.bias.zero_()
        _, g = with_state.remember(x, torch.full((1, 24), 3.0), memory)
    assert float(g) == pytest.approx(1 / (1 + math.exp(-3.0)))
    with pytest.raises(ValueError, match="memory_gate_inputs"):
        PolyceptaConfig(memory="gated", memory_gate_inputs="state")


def test_memory_checkpoints_without_the_gate_inputs_field_read_the_state(tmp_path):
    from polycepta.appearance.checkpoint import load_polycepta, save_checkpoint

    cell = _cell(PolyceptaConfig(memory="gated", memory_gate_inputs="state+agreement"))
    path = save_checkpoint(tmp_path / "old.pt", cell)
    payload = torch.load(path, weights_only=True)
    del payload["config"]["memory_gate_inputs"]  # written before the field existed
    torch.save(payload, path)
    loaded, _ = load_polycepta(path)
    assert loaded.config.memory_gate_inputs == "state+agreement"
    torch.testing.assert_close(loaded.memory_gate.weight, cell.memory_gate.weight)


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


@pytest.mark.parametrize("gate_inputs", ["agreement", "state+agreement", "context"])
def test_scripted_and_onnx_steps_agree_with_eager(tmp_path, gate_inputs):
    cell = _cell(PolyceptaConfig(memory="gated", memory_gate_inputs=gate_inputs))
    with torch.no_grad():
        cell.memory_gate.weight.normal_()
    x = torch.randn(3, 576)
    state = torch.randn(3, cell.config.state_width)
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
    np.testing.assert_array_equal(bank.last_agreement(np.array([7, 9])), 0.0)
    second = first[1] * 2.0 + first[0]  # cos with the memory (first[1]'s direction), by hand
    bank.update(np.array([9]), second[None])
    assert bank.last_memory_gate(np.array([9]))[0] == pytest.approx(0.1, abs=1e-6)
    want = second @ first[1] / np.linalg.norm(second) / np.linalg.norm(first[1])
    assert bank.last_agreement(np.array([9]))[0] == pytest.approx(want, abs=1e-6)
    assert bank.states(np.array([7])).shape == (1, 600)
    unit = first[0] / np.linalg.norm(first[0])
    np.testing.assert_allclose(bank.states(np.array([7]))[0, 24:], unit, atol=1e-6)
    paper = AppearanceStateBank(_cell(PolyceptaConfig()))
    paper.add(np.array([1]))
    paper.update(np.array([1]), first[:1])
    assert np.isnan(paper.last_memory_gate(np.array([1]))[0])


def test_bank_reads_the_memory_for_the_gap_and_the_paper_cell_ignores_gaps():
    cell = _cell()
    with torch.no_grad():
        cell.memory_readout.copy_(torch.tensor([1.0, -2.0, 0.3]))
    bank = AppearanceStateBank(cell, runtime="eager", read="readout")
    rng = np.random.default_rng(1)
    bank.add(np.array([4, 5]))
    for _ in range(3):
        bank.update(np.array([4, 5]), rng.normal(size=(2, 576)).astype(np.float32))
    step_hat, _ = bank.predict(np.array([4, 5]))
    got, has = bank.predict(np.array([5, 4]), np.array([30, 1]))
    assert has.all()
    memory = torch.from_numpy(bank.states(np.array([5, 4]))[:, 24:])
    want = cell.read_memory(
        torch.from_numpy(step_hat[::-1].copy()), memory, torch.tensor([30.0, 1.0])
    )
    np.testing.assert_allclose(got, want.detach().numpy(), atol=1e-6)
    paper = AppearanceStateBank(without_memory(cell), runtime="eager")
    paper.add(np.array([1]))
    paper.update(np.array([1]), rng.normal(size=(1, 576)).astype(np.float32))
    np.testing.assert_array_equal(
        paper.predict(np.array([1]), np.array([30]))[0], paper.predict(np.array([1]))[0]
    )


def test_bank_gives_the_memory_alone_by_default_for_any_gap():
    cell = _cell()
    bank = AppearanceStateBank(cell, runtime="eager")
    assert bank.read == "memory"
    rng = np.random.default_rng(2)
    crops = rng.normal(size=(3, 1, 576)).astype(np.float32)
    bank.add(np.array([8]))
    for crop in crops:
        bank.update(np.array([8]), crop)
    unit = crops[:, 0] / np.linalg.norm(crops[:, 0], axis=1, keepdims=True)
    want = 0.9 * (0.9 * unit[0] + 0.1 * unit[1]) + 0.1 * unit[2]  # the initial gate, 0.1
    for gap in (1, 30):
        got, has = bank.predict(np.array([8]), np.array([gap]))
        assert has[0]
        np.testing.assert_allclose(got[0], want, atol=1e-5)
    step_hat, _ = bank.predict(np.array([8]))  # no gap: the step's estimate
    np.testing.assert_allclose(step_hat[0], crops[-1, 0], atol=1e-5)  # identity init
    with pytest.raises(ValueError, match="read"):
        AppearanceStateBank(cell, read="latest")


def test_with_and_without_memory_keep_the_papers_parameters():
    paper = _cell(PolyceptaConfig(), seed=3)
    cell = with_memory(paper)
    assert cell.use_memory and cell.config.state_width == 600
    back = without_memory(cell)
    for name, value in paper.state_dict().items():
        torch.testing.assert_close(back.state_dict()[name], value)
    old = _cell(PolyceptaConfig(memory="gated", memory_gate_inputs="state+agreement"))
    refit = with_memory(without_memory(old))  # a memory fitted again is today's default
    assert refit.config.memory_gate_inputs == "agreement"
    assert refit.memory_gate.weight.shape == (1, 1)
    with pytest.raises(ValueError, match="not a paper cell"):  # 16-d state into a 24-d cell
        with_memory(_cell(PolyceptaConfig(d_state=16)), d_state=24)


def test_train_memory_gated_writes_a_memory_cell_that_tracks(synthetic_sequence, tmp_path):
    from polycepta.appearance.checkpoint import load_polycepta
    from polycepta.cli import main

    out, cache = tmp_path / "memory.pt", tmp_path / "cache"
    argv = ["train", synthetic_sequence, "--out", out, "--epochs", 1, "--memory", "gated"]
    assert main([str(a) for a in [*argv, "--cache-dir", cache, "--quiet"]]) == 0
    model, meta = load_polycepta(out)
    assert model.use_memory and meta["memory_fit"]["steps"] == MemoryFitConfig().steps
    assert set(meta["validation_readout"]) == {f"gap{k}" for k in (1, 3, 8, 15, 30)}
    result = tmp_path / "tracks.txt"
    track = ["track", synthetic_sequence, "--cue", "polycepta", "--model", out, "--out", result]
    assert main([str(a) for a in [*track, "--quiet"]]) == 0
    assert result.stat().st_size > 0


def test_study_reads_a_memory_cell_for_each_gap():
    from polycepta.study.rows import ROW_BY_KEY
    from polycepta.study.table import method_estimates

    objects = _crossing_objects()
    cell = _cell()
    with torch.no_grad():
        cell.memory_readout.copy_(torch.tensor([0.0, -3.0, 0.0]))  # w_1 = 0.5, w_4 = 0.01
    outputs = method_estimates(ROW_BY_KEY["full"], cell, objects, (1, 4))
    for gap in (1, 4):
        np.testing.assert_allclose(outputs.at(gap), memory_estimates(cell, objects, gap), atol=1e-6)
    assert not np.allclose(outputs.at(1), outputs.at(4))
    paper = method_estimates(ROW_BY_KEY["full"], without_memory(cell), objects, (1, 4))
    assert paper.by_gap is None and paper.at(4) is paper.estimates
