"""The selection rules of bench/kitti3d.py's robust protocol (mean rank, leave one out)."""

from __future__ import annotations

import pytest

from conftest import import_bench


@pytest.fixture(scope="module")
def kb():
    yield from import_bench("kitti3d")


# Point "spike" wins one sequence by a lot and loses the others; "steady" is second everywhere.
TABLE = {
    "default": {"a": 50.0, "b": 60.0, "c": 70.0, "d": 40.0},
    "spike": {"a": 90.0, "b": 55.0, "c": 65.0, "d": 40.0},
    "steady": {"a": 51.0, "b": 61.0, "c": 71.0, "d": 40.0},
}
SEQS = ["a", "b", "c", "d"]


def test_mean_rank_ties_and_robust_choice(kb):
    ranks = kb.mean_rank(TABLE, SEQS)
    # a: spike 1, steady 2, default 3; b, c: steady 1, default 2, spike 3; d: all tie at 2
    assert ranks == pytest.approx({"default": 9 / 4, "spike": 9 / 4, "steady": 6 / 4})
    assert kb.RULES["best mean rank"](TABLE, SEQS) == "steady"
    assert kb.RULES["best mean HOTA"](TABLE, SEQS) == "spike"


def test_leave_one_out_scores_each_rule_on_held_out_sequences(kb):
    loo = kb.leave_one_out(TABLE, SEQS, "default")
    rank = loo["best mean rank"]
    assert rank["picks"] == ["steady"] * 4
    assert rank["gains"] == pytest.approx([1, 1, 1, 0])
    # the mean-HOTA rule picks spike whenever sequence a is in the training folds
    hota = loo["best mean HOTA"]
    assert hota["picks"] == ["steady", "spike", "spike", "spike"]
    assert hota["mean_gain"] == pytest.approx((1 - 5 - 5 + 0) / 4)


def test_grid_points_cover_the_product(kb):
    points = kb.grid_points()
    assert len(points) == 3 * 3 * 3 * 2
    default = points["default | dist 2 | high 2 | low -2.5"]
    assert default == {
        "cost": "dist",
        "dist_gate": 2.0,
        "high_score": 2.0,
        "new_track_score": 2.0,
        "low_score": -2.5,
    }
