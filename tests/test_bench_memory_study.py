"""bench/memory_study.py's rows: each estimate scored on the same objects and gaps."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import import_bench
from helpers.objects import fake_objects
from polycepta.appearance.model import Polycepta, PolyceptaConfig
from polycepta.data.quality import quality_report, raw_estimates

GAPS = (1, 3, 8)


@pytest.fixture(scope="module")
def study():
    yield from import_bench("memory_study")


def _identity_memory_cell() -> Polycepta:
    """A memory cell that expects the last crop whole: the estimate is X_t (D = 1,
    W_proj = 0), the gate always 1 (the memory is X_t / |X_t|) and the readout the memory."""
    cell = Polycepta(PolyceptaConfig(memory="gated")).eval()
    with torch.no_grad():
        cell.memory_gate.bias.fill_(40.0)
        cell.memory_readout.copy_(torch.tensor([-40.0, 0.0, 0.0]))
    return cell


def test_rows_score_every_estimate_and_the_identity_cells_equal_raw(study):
    objects = fake_objects(n_objects=8, length=12, noise=2.0, scenes=1)
    rows = dict(study.rows_for(objects, {"m.pt": _identity_memory_cell()}, GAPS))
    assert list(rows) == ["raw embedding", "EMA 0.9", "paper cell (memory off)", "m.pt"]
    raw = quality_report(objects, raw_estimates(objects), GAPS)
    assert rows["raw embedding"] == raw
    for name in ("paper cell (memory off)", "m.pt"):
        for gap in GAPS:
            got, want = rows[name][f"gap{gap}"], raw[f"gap{gap}"]
            assert (got["switches"], got["pairs"]) == (want["switches"], want["pairs"])
            assert got["similarity"] == pytest.approx(want["similarity"], abs=1e-5)
    assert raw["gap1"]["switches"] > 0  # noisy enough that the rows can differ
    ema = rows["EMA 0.9"]["gap1"]["similarity"]
    assert ema != pytest.approx(raw["gap1"]["similarity"], abs=1e-3)


def test_cell_text_shows_switches_over_pairs_or_a_dash(study):
    report = {"gap1": {"switches": 3, "pairs": 40}, "gap30": {"switches": 0, "pairs": 0}}
    assert study._cell(report, 1) == "3 / 40"
    assert study._cell(report, 30) == "-"


def test_fake_objects_have_pairs_at_every_gap():
    objects = fake_objects(n_objects=8, length=12, scenes=1)
    report = quality_report(objects, raw_estimates(objects), GAPS)
    assert all(report[f"gap{k}"]["pairs"] > 0 for k in GAPS)
    assert np.isfinite([report[f"gap{k}"]["similarity"] for k in GAPS]).all()
