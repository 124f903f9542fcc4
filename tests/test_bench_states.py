"""bench/bench_states.py: the step's rate and its per-operator profile."""

from __future__ import annotations

import pytest
import torch

from conftest import import_bench
from polycepta.appearance.model import Polycepta, PolyceptaConfig

pytest.importorskip("onnxruntime")


@pytest.fixture(scope="module")
def bench():
    yield from import_bench("bench_states")


@pytest.mark.parametrize("memory", ["none", "gated"])
def test_profile_counts_the_fused_graph_nodes(bench, memory):
    run_us, table = bench.operator_profile(
        Polycepta(PolyceptaConfig(memory=memory)).eval(), n=4, runs=5
    )
    # The fused step keeps the cell's nine LayerNorms as single nodes (opset 17).
    assert table["LayerNormalization"][1] == 9
    assert ("ReduceSum" in table) == (memory == "gated")  # the memory's norms
    kernels = sum(us for us, _ in table.values())
    assert 0 < kernels <= run_us
    assert list(table.values()) == sorted(table.values(), key=lambda v: -v[0])


def test_steps_per_second_counts_calls(bench):
    calls = []
    rate = bench.steps_per_second(lambda x, h: calls.append(1), torch.zeros(1), None, 0.01)
    assert rate > 0 and len(calls) >= 30  # 20 warm-up calls, then tens at a time
