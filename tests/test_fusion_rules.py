"""The stage-1 association rules on hand-made matrices (polycepta.tracking.fusion)."""

from __future__ import annotations

import numpy as np
import pytest

from polycepta.structures import PolyceptaError
from polycepta.tracking.config import FusionConfig
from polycepta.tracking.cost import FORBIDDEN, fuse_costs
from polycepta.tracking.fusion import (
    PairEvidence,
    appearance_distance,
    elapsed_alpha,
    fused_cost,
    pair_reliability,
)

# Two tracks, two detections: track 0 overlaps both detections, track 1 only detection 1.
IOU = np.array([[0.8, 0.4], [0.0, 0.6]])
SIM = np.array([[0.9, 0.2], [0.1, 0.7]])


def evidence(motion_age=(1 / 30, 1 / 30), track_app=(True, True), det_app=(True, True)):
    return PairEvidence(
        motion_cost=1.0 - IOU,
        iou=IOU,
        similarity=SIM,
        motion_valid=np.ones(2, bool),
        track_has_appearance=np.array(track_app),
        det_has_appearance=np.array(det_app),
        appearance_age=np.array([0.0, 0.0]),
        motion_age=np.array(motion_age),
    )


def test_paper_rule_is_the_papers_fusion_unchanged():
    config = FusionConfig(alpha=0.3, alpha_high=None)
    ev = evidence()
    expected = fuse_costs(
        1.0 - IOU, SIM, np.ones(2, bool), np.ones(2, bool), np.ones(2, bool), config
    )
    np.testing.assert_array_equal(fused_cost(ev, config), expected)
    # By hand: 0.3 * 0.2 + 0.7 * 0.1 = 0.13; the pair without overlap is gated.
    assert fused_cost(ev, config)[0, 0] == pytest.approx(0.13)
    assert fused_cost(ev, config)[1, 0] == FORBIDDEN


def test_min_rule_by_hand():
    config = FusionConfig(rule="min", proximity_iou=0.5, appearance_thresh=0.25)
    cost = fused_cost(evidence(), config)
    # (0, 0): min(0.2, (1 - 0.9) / 2 = 0.05); (0, 1): IoU 0.4 under the gate: motion 0.6;
    # (1, 0): no overlap: forbidden; (1, 1): min(0.4, 0.15).
    np.testing.assert_allclose(cost[0, [0, 1]], [0.05, 0.6])
    assert cost[1, 0] == FORBIDDEN
    assert cost[1, 1] == pytest.approx(0.15)


def test_min_rule_appearance_above_threshold_is_no_evidence():
    config = FusionConfig(rule="min", proximity_iou=0.5, appearance_thresh=0.1)
    cost = fused_cost(evidence(), config)
    assert cost[1, 1] == pytest.approx(0.4)  # distance 0.15 > 0.1: motion alone
    assert cost[0, 0] == pytest.approx(0.05)


def test_min_rule_never_raises_a_motion_cost():
    config = FusionConfig(rule="min", proximity_iou=0.0, appearance_thresh=1.0)
    cost = fused_cost(evidence(), config)
    finite = np.isfinite(cost)
    assert (cost[finite] <= (1.0 - IOU)[finite] + 1e-12).all()


def test_elapsed_alpha_follows_seconds_since_the_last_measurement():
    config = FusionConfig(alpha=0.3, alpha_high=0.7, frame_rates=(10.0, 25.0))
    alpha = elapsed_alpha(np.array([1 / 30, 1 / 25, 1 / 10, 1.0, np.sqrt(1 / 250)]), config)
    # Geometric middle of 1/25 and 1/10 s: halfway between the weights.
    np.testing.assert_allclose(alpha.ravel(), [0.7, 0.7, 0.3, 0.3, 0.5])


def test_elapsed_rule_gives_a_lost_track_the_low_frame_rate_weight():
    config = FusionConfig(rule="elapsed", alpha=0.3, alpha_high=0.7)
    ev = evidence(motion_age=(1 / 30, 0.5))
    cost = fused_cost(ev, config)
    assert cost[0, 0] == pytest.approx(0.7 * 0.2 + 0.3 * 0.1)
    assert cost[1, 1] == pytest.approx(0.3 * 0.4 + 0.7 * 0.3)
    # At the frame rate's own interval it is the paper rule at that frame rate.
    paper = fused_cost(evidence(), FusionConfig(alpha=0.3, alpha_high=0.7).at_frame_rate(30))
    np.testing.assert_allclose(fused_cost(evidence(), config), paper)


def test_elapsed_config_keeps_its_two_weights_at_any_frame_rate():
    config = FusionConfig(rule="elapsed", alpha=0.3, alpha_high=0.7)
    assert config.at_frame_rate(7.0) is config


def test_reliability_is_the_margin_over_rivals_times_freshness():
    config = FusionConfig(rule="evidence", margin=0.2, age_seconds=2.0)
    ev = evidence()
    r = pair_reliability(ev, config)
    # (0, 0): row rival 0.2 (margin 0.7), column: track 1 has no overlap -> no rival: 1.
    # (0, 1): row margin 0.2 - 0.9 < 0; (1, 1): row alone, column rival 0.2: 0.5 / 0.2 -> 1.
    np.testing.assert_allclose(r, [[1.0, 0.0], [0.0, 1.0]])
    aged = PairEvidence(**{**ev.__dict__, "appearance_age": np.array([2.0, 0.0])})
    np.testing.assert_allclose(pair_reliability(aged, config)[0, 0], np.exp(-1.0))


def test_evidence_rule_falls_back_to_motion_where_appearance_is_worth_nothing():
    config = FusionConfig(rule="evidence", alpha=0.3, alpha_high=0.7, margin=0.2)
    cost = fused_cost(evidence(), config)
    assert cost[0, 1] == pytest.approx(0.6)  # reliability 0: motion alone
    assert cost[0, 0] == pytest.approx(0.7 * 0.2 + 0.3 * 0.1)


def test_rules_with_no_appearance_are_motion_only():
    ev = evidence(track_app=(False, False))
    motion = fused_cost(ev, FusionConfig())
    for rule in ("elapsed", "min", "evidence"):
        np.testing.assert_allclose(fused_cost(ev, FusionConfig(rule=rule)), motion)


def test_appearance_distance_is_botsorts():
    np.testing.assert_allclose(appearance_distance(np.array([1.0, 0.0, -1.0])), [0, 0.5, 1])


@pytest.mark.parametrize(
    "field, value",
    [
        ("rule", "sum"),
        ("proximity_iou", 1.5),
        ("appearance_thresh", np.nan),
        ("margin", -1.0),
        ("age_seconds", 0.0),
    ],
)
def test_bad_rule_settings_are_refused(field, value):
    with pytest.raises(PolyceptaError, match=field.split("_")[0]):
        FusionConfig(**{field: value})


def _ids_per_frame(config, frames):
    from polycepta.tracking.tracker import Tracker

    tracker = Tracker(config, frame_rate=10.0)
    return [
        sorted(tracker.update(np.array(rows, float).reshape(-1, 5))[:, 4].astype(int))
        for rows in frames
    ]


def test_recovery_by_last_observed_box_keeps_a_stopped_person():
    """Walking right 10 px a frame, hidden for 3 frames, found where last seen: the Kalman
    prediction has run 40 px ahead (no overlap), the last observed box has not."""
    from polycepta.tracking.config import TrackerConfig

    walk = [[[10.0 * t, 0, 10.0 * t + 20, 50, 0.9]] for t in range(6)]
    frames = [*walk, [], [], [], [[50.0, 0, 70, 50, 0.9]], [[50.0, 0, 70, 50, 0.9]]]
    plain = _ids_per_frame(TrackerConfig(), frames)
    recovered = _ids_per_frame(TrackerConfig(recover_iou=0.3), frames)
    assert plain[-1] != [1] and recovered[-2:] == [[1], [1]]


def test_cascade_gives_a_detection_to_the_followed_track_before_a_lost_one():
    from polycepta.tracking.config import TrackerConfig

    a, b = [0.0, 0, 40, 80, 0.9], [30.0, 0, 70, 80, 0.9]
    frames = [[a, b]] * 3 + [[a]] * 2 + [[[20.0, 0, 60, 80, 0.9]]]
    together = _ids_per_frame(TrackerConfig(), frames)
    cascade = _ids_per_frame(TrackerConfig(cascade_seconds=0.0), frames)
    assert together[-1] == [2]  # the lost track, whose prediction overlaps more
    assert cascade[-1] == [1]  # the followed track first
    # A track lost for less than the cascade's seconds still competes with the others.
    assert _ids_per_frame(TrackerConfig(cascade_seconds=0.5), frames)[-1] == [2]


@pytest.mark.parametrize("field, value", [("cascade_seconds", -1.0), ("recover_iou", 0.0)])
def test_bad_stage_one_settings_are_refused(field, value):
    from polycepta.tracking.config import TrackerConfig

    with pytest.raises(PolyceptaError, match=field):
        TrackerConfig(**{field: value})


def test_buffered_iou_widens_both_boxes_by_the_seconds_unchecked():
    from polycepta.tracking.association import buffered_iou
    from polycepta.tracking.config import TrackerConfig
    from polycepta.tracking.frame import FrameContext
    from polycepta.tracking.tracker import Tracker

    tracker = Tracker(TrackerConfig(iou_buffer=0.5, iou_buffer_per_second=1.0), frame_rate=10.0)
    tracker._last = np.array([9, 5])  # tracks last measured 1 and 5 frames ago
    boxes = np.array([[20.0, 0.0, 30.0, 10.0]])
    ctx = FrameContext(
        now=10,
        track_boxes=np.array([[0.0, 0.0, 10.0, 10.0], [0.0, 0.0, 10.0, 10.0]]),
        iou_high=np.zeros((2, 1)),
        boxes=boxes,
        scores=np.array([0.9]),
        cls=np.array([-1]),
        high=np.array([0]),
        det_emb=np.zeros((1, 0)),
        det_valid=np.zeros(1, bool),
    )
    iou = buffered_iou(tracker, ctx, np.array([0, 1]), np.array([0]))
    # Track 0: buffer 0.6 -> boxes [-6, 16] and [14, 36] in x, [-6, 16] in y: 2 x 22 shared.
    # Track 1: buffer 1.0 -> [-10, 20] and [10, 40]: 10 x 30 of 900 + 900 - 300.
    np.testing.assert_allclose(iou[:, 0], [44 / (2 * 484 - 44), 300 / 1500])


@pytest.mark.parametrize("rule", ["paper", "elapsed", "min", "evidence"])
@pytest.mark.parametrize("shape", [(0, 3), (2, 0), (0, 0)])
def test_rules_take_empty_matrices(rule, shape):
    m, n = shape
    ev = PairEvidence(
        motion_cost=np.ones(shape),
        iou=np.zeros(shape),
        similarity=np.zeros(shape),
        motion_valid=np.ones(m, bool),
        track_has_appearance=np.ones(m, bool),
        det_has_appearance=np.ones(n, bool),
        appearance_age=np.zeros(m),
        motion_age=np.full(m, 0.1),
    )
    assert fused_cost(ev, FusionConfig(rule=rule)).shape == shape
