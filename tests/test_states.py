"""The appearance state bank: isolation of tracks under any sequence of operations."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from polycepta.appearance.model import Polycepta, PolyceptaConfig
from polycepta.appearance.states import AppearanceStateBank

CFG = PolyceptaConfig(d_feature=12, d_state=6, d_latent=2, identity_init=False)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return Polycepta(CFG).eval()


def _embedding(track_id: int, step: int) -> np.ndarray:
    return (
        np.random.default_rng(track_id * 1000 + step).normal(size=CFG.d_feature).astype(np.float32)
    )


operation = st.tuples(
    st.sampled_from(["add", "update", "remove"]),
    st.lists(st.integers(min_value=1, max_value=12), min_size=1, max_size=6, unique=True),
)


@settings(max_examples=25, deadline=None)
@given(st.lists(operation, min_size=1, max_size=25))
def test_each_track_evolves_as_if_alone(model, operations):
    bank = AppearanceStateBank(model, capacity=2)  # small: forces growth and row recycling
    history: dict[int, list[np.ndarray]] = {}
    for step, (kind, ids) in enumerate(operations):
        if kind == "add":
            ids = [i for i in ids if i not in history]
            bank.add(np.array(ids))
            history.update({i: [] for i in ids})
        elif kind == "update":
            ids = [i for i in ids if i in history]
            embeddings = np.stack([_embedding(i, step) for i in ids]) if ids else np.zeros((0, 12))
            bank.update(np.array(ids, dtype=np.int64), embeddings)
            for i, e in zip(ids, embeddings, strict=True):
                history[i].append(e)
        else:
            bank.remove(np.array(ids))
            for i in ids:
                history.pop(i, None)
    assert len(bank) == len(history)
    for track_id, seen in history.items():
        h = torch.zeros(1, CFG.d_state)
        x_hat = None
        with torch.no_grad():
            for e in seen:
                x_hat, h = model.step(torch.from_numpy(e[None]), h)
        ids = np.array([track_id])
        # Batched and single-row float32 products round differently; LayerNorm after every
        # step can amplify that to ~1e-4. A leak between tracks would be of order 1.
        np.testing.assert_allclose(bank.states(ids), h.numpy(), atol=5e-4)
        estimate, has = bank.predict(ids)
        assert has[0] == bool(seen)
        if seen:
            np.testing.assert_allclose(estimate, x_hat.numpy(), atol=5e-4)


def test_unknown_and_duplicate_ids_are_refused(model):
    bank = AppearanceStateBank(model)
    bank.add(np.array([3]))
    with pytest.raises(ValueError):
        bank.add(np.array([3]))
    with pytest.raises(KeyError, match="track 9"):
        bank.predict(np.array([9]))
    bank.remove(np.array([9]))  # removing a track that is gone is harmless


def test_rows_are_recycled(model):
    bank = AppearanceStateBank(model, capacity=4)
    for start in range(0, 400, 4):
        ids = np.arange(start, start + 4)
        bank.add(ids)
        bank.update(ids, np.ones((4, CFG.d_feature), np.float32))
        bank.remove(ids)
    assert bank.capacity == 4 and len(bank) == 0


def test_reset_forgets_everything(model):
    bank = AppearanceStateBank(model)
    bank.add(np.array([1, 2]))
    bank.reset()
    assert len(bank) == 0 and 1 not in bank
    bank.add(np.array([1]))
    assert np.all(bank.states(np.array([1])) == 0)


def test_gate_diagnostics(model):
    bank = AppearanceStateBank(model)
    bank.add(np.array([1]))
    assert np.isnan(bank.last_update_gate(np.array([1]))[0])
    bank.update(np.array([1]), np.ones((1, CFG.d_feature), np.float32))
    assert 0.0 < bank.last_update_gate(np.array([1]))[0] < 1.0


def test_track_rows_find_assign_release():
    from polycepta.structures import TrackRows

    rows = TrackRows(capacity=2)
    first = rows.assign(np.array([30, 10]))
    assert sorted(first.tolist()) == [0, 1]
    np.testing.assert_array_equal(rows.find(np.array([10, 30, 99])), [first[1], first[0], -1])
    grown = rows.assign(np.array([10, 20, 40]))  # 10 is held: same row; two new rows
    assert grown[0] == first[1] and rows.capacity == 4 and set(grown[1:]) == {2, 3}
    freed = rows.release(np.array([30, 77]))
    np.testing.assert_array_equal(freed, [first[0]])
    assert rows.assign(np.array([50]))[0] == first[0]  # the freed row is reused
    np.testing.assert_array_equal(rows.ids(), [10, 20, 40, 50])


@pytest.mark.parametrize("memory", ["none", "gated"])
def test_bank_runtimes_agree_with_the_eager_cell(memory):
    pytest.importorskip("onnxruntime")
    from polycepta.appearance.model import PolyceptaConfig

    torch.manual_seed(3)
    model = Polycepta(PolyceptaConfig(memory=memory)).eval()
    with torch.no_grad():
        model.proj_x.weight.normal_(std=0.05)  # a cell whose estimate is not the identity
    rng = np.random.default_rng(0)
    x = rng.normal(size=(3, 6, 576)).astype(np.float32)
    banks = {r: AppearanceStateBank(model, runtime=r) for r in ("eager", "torchscript", "onnx")}
    ids = np.arange(6)
    for bank in banks.values():
        bank.add(ids)
        for t in range(3):
            bank.update(ids, x[t])
    want, _ = banks["eager"].predict(ids)
    for name in ("torchscript", "onnx"):
        got, _ = banks[name].predict(ids)
        np.testing.assert_allclose(got, want, atol=1e-5, err_msg=name)
        np.testing.assert_allclose(banks[name].states(ids), banks["eager"].states(ids), atol=1e-5)
    with pytest.raises(ValueError, match="runtime"):
        AppearanceStateBank(model, runtime="gpu")
