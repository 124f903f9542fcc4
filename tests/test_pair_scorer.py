"""The learned pair scorer and the ``learned`` stage-1 rule (polycepta.tracking.pair_scorer)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from conftest import import_bench
from polycepta.structures import PolyceptaError
from polycepta.tracking.config import FusionConfig, TrackerConfig
from polycepta.tracking.cost import FORBIDDEN
from polycepta.tracking.fusion import PairEvidence, fused_cost
from polycepta.tracking.pair_scorer import (
    FEATURES,
    PairInputs,
    PairScorer,
    load_pair_scorer,
    pair_features,
    rival_margin,
)
from polycepta.tracking.tracker import Tracker

IOU = np.array([[0.8, 0.4, 0.0], [0.0, 0.6, 0.3]])
SIM = np.array([[0.9, 0.2, 0.5], [0.1, 0.7, 0.75]])


def inputs(app=None):
    return PairInputs(
        iou=IOU,
        similarity=SIM,
        appearance_valid=np.ones((2, 3), bool) if app is None else app,
        motion_seconds=np.array([0.04, 0.4]),
        appearance_seconds=np.array([0.04, 2.0]),
        score=np.array([0.9, 0.5, 1.0]),
    )


def one_feature_scorer(name: str, weight: float, bias: float = 0.0) -> PairScorer:
    weights = tuple(weight if f == name else 0.0 for f in FEATURES)
    zeros, ones = (0.0,) * len(FEATURES), (1.0,) * len(FEATURES)
    return PairScorer(weights=weights, bias=bias, mean=zeros, scale=ones)


def test_rival_margin_by_hand():
    values = np.array([[0.9, 0.2, 0.5], [0.1, 0.7, 0.75]])
    valid = np.array([[True, True, False], [True, True, True]])
    # Row 0: 0.9 - 0.2, 0.2 - 0.9; the third is not a candidate. Row 1: rivals 0.75 / 0.75 / 0.7.
    expected = np.array([[0.7, -0.7, 0.0], [-0.65, -0.05, 0.05]])
    np.testing.assert_allclose(rival_margin(values, valid), expected, atol=1e-12)
    # A lone candidate has no rival: full margin.
    np.testing.assert_allclose(rival_margin(values[:1, :1], valid[:1, :1]), [[1.0]])


def test_features_by_hand():
    x = pair_features(inputs())
    assert x.shape == (2, 3, len(FEATURES))
    col = {name: x[..., i] for i, name in enumerate(FEATURES)}
    np.testing.assert_allclose(col["iou"], IOU)
    np.testing.assert_allclose(col["similarity"], SIM)
    # Similarity margins among the overlapping pairs only: (0, 2) and (1, 0) do not overlap.
    np.testing.assert_allclose(col["similarity_margin_row"][0], [0.7, -0.7, 0.0], atol=1e-12)
    np.testing.assert_allclose(col["similarity_margin_column"][:, 1], [-0.5, 0.5], atol=1e-12)
    np.testing.assert_allclose(col["log_motion_seconds"][:, 0], np.log([0.04, 0.4]))
    np.testing.assert_allclose(col["score"][1], [0.9, 0.5, 1.0])
    np.testing.assert_allclose(col["iou_x_log_motion_seconds"][1, 1], 0.6 * np.log(0.4))
    np.testing.assert_allclose(col["similarity_x_iou"], SIM * IOU)


def test_features_without_appearance_are_zero_and_flagged():
    app = np.array([[True, True, True], [False, False, False]])
    col = {name: pair_features(inputs(app))[..., i] for i, name in enumerate(FEATURES)}
    for name in ("similarity", "has_appearance", "log_appearance_seconds"):
        np.testing.assert_array_equal(col[name][1], 0.0)
    np.testing.assert_array_equal(col["has_appearance"][0], 1.0)


def test_probability_is_the_logistic_of_the_standardised_features():
    scorer = one_feature_scorer("iou", weight=2.0, bias=-1.0)
    np.testing.assert_allclose(scorer.probability(inputs()), 1 / (1 + np.exp(1.0 - 2.0 * IOU)))
    shifted = PairScorer(
        weights=scorer.weights,
        bias=-1.0,
        mean=tuple(0.5 if f == "iou" else 0.0 for f in FEATURES),
        scale=tuple(0.25 if f == "iou" else 1.0 for f in FEATURES),
    )
    np.testing.assert_allclose(shifted.logit(pair_features(inputs())), 2 * (IOU - 0.5) / 0.25 - 1)


@settings(max_examples=40, deadline=None)
@given(
    iou=arrays(float, (3, 4), elements=st.floats(0.0, 1.0)),
    sim=arrays(float, (3, 4), elements=st.floats(-1.0, 1.0)),
)
def test_learned_rule_keeps_the_motion_gate_and_probabilities(iou, sim):
    ev = PairEvidence(
        motion_cost=1 - iou,
        iou=iou,
        similarity=sim,
        motion_valid=np.array([True, True, False]),
        track_has_appearance=np.ones(3, bool),
        det_has_appearance=np.ones(4, bool),
        appearance_age=np.zeros(3),
        motion_age=np.full(3, 0.04),
    )
    cost = fused_cost(ev, FusionConfig(rule="learned"), one_feature_scorer("similarity", 3.0))
    gated = (iou <= 0.0) & np.array([True, True, False])[:, None]
    assert np.all(cost[gated] == FORBIDDEN)
    np.testing.assert_allclose(cost[~gated], (1 - 1 / (1 + np.exp(-3.0 * sim)))[~gated])


def test_learned_rule_needs_a_scorer():
    ev = PairEvidence(
        motion_cost=1 - IOU,
        iou=IOU,
        similarity=SIM,
        motion_valid=np.ones(2, bool),
        track_has_appearance=np.ones(2, bool),
        det_has_appearance=np.ones(3, bool),
        appearance_age=np.zeros(2),
        motion_age=np.zeros(2),
    )
    with pytest.raises(ValueError, match="pair scorer"):
        fused_cost(ev, FusionConfig(rule="learned"))


def test_scorer_files_round_trip_and_bad_files_are_refused(tmp_path):
    scorer = one_feature_scorer("iou", 1.5, 0.25)
    scorer.save(tmp_path / "s.json")
    assert load_pair_scorer(tmp_path / "s.json") == scorer
    with pytest.raises(PolyceptaError, match=r"missing\.json"):
        load_pair_scorer(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(PolyceptaError, match="not a scorer file"):
        load_pair_scorer(tmp_path / "bad.json")
    data = scorer.to_dict() | {"features": ["iou"]}
    (tmp_path / "old.json").write_text(json.dumps(data))
    with pytest.raises(PolyceptaError, match="refit"):
        load_pair_scorer(tmp_path / "old.json")


def test_the_shipped_scorer_loads_and_prefers_overlap_and_likeness():
    scorer = load_pair_scorer()
    assert "training halves" in scorer.provenance
    p = scorer.probability(inputs())
    assert p[0, 0] > p[0, 1]  # more overlap and more alike
    assert p[1, 1] > p[1, 0]


def test_tracker_logs_every_stage1_match_and_tracks_with_the_learned_rule():
    boxes = np.array([[10.0, 10.0, 50.0, 90.0, 0.9], [200.0, 10.0, 240.0, 90.0, 0.8]])
    logged = []
    config = TrackerConfig(fusion=FusionConfig(rule="learned"))
    tracker = Tracker(config, frame_rate=25.0)
    tracker.pair_log = lambda *args: logged.append(args)
    for step in range(4):
        out = tracker.update(boxes + np.array([3.0 * step, 0, 3.0 * step, 0, 0]))
    assert sorted(out[:, 4].tolist()) == [1.0, 2.0]
    frame, ids, observed, observed_frame, det_boxes, ev = logged[-1]
    assert frame == 4 and sorted(ids.tolist()) == [1, 2]
    assert observed.shape == (2, 4) and det_boxes.shape == (2, 4)
    assert observed_frame.tolist() == [3, 3] and ev.iou.shape == (2, 2)
    np.testing.assert_allclose(ev.det_score, [0.9, 0.8])


@pytest.fixture(scope="module")
def errors():
    yield from import_bench("association_errors")


def test_decisions_are_sorted_into_their_categories(errors):
    # Tracks on persons 7, 8, 7 (a twin), 9, 5; detections on 7, 8 (forbidden for track 1),
    # nobody, 9.
    who = np.array([7, 8, 7, 9, 5])
    what = np.array([7, 8, -1, 9])
    cost = np.full((5, 4), 0.5)
    cost[1, 1] = FORBIDDEN
    cost[3, 3] = 0.95
    matches = np.array([[0, 0], [1, 2], [4, 3]])
    counts = errors.categorise(who, what, cost, matches, limit=0.8)
    assert counts == {
        "right": 1,  # track 0
        "refused_gate": 1,  # track 1 (took detection 2 instead, but its own was forbidden)
        "lost_to_twin": 1,  # track 2: its person's detection went to track 0
        "refused_cost": 1,  # track 3
        "took_other": 1,  # track 4: person 5 has no detection, took person 9's
    }
