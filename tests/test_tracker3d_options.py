"""The 3D tracker's output and life-cycle options of issue #17: reporting coasted tracks,
track confidence, score-dependent measurement noise, coasting that grows with track age, and
the help text every config field gets in ``track3d --help``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from polycepta.commands.track3d import field_help
from polycepta.structures import PolyceptaError
from polycepta.tracking3d.config3d import Fusion2DConfig, Tracker3DConfig
from polycepta.tracking3d.kalman3d import KalmanFilter3D
from polycepta.tracking3d.tracker3d import Frame3D, Tracker3D

NONE = Frame3D(np.zeros((0, 7)), np.zeros(0))


def car(x: float, z: float = 20.0) -> np.ndarray:
    return np.array([[x, 1.6, z, 4.0, 1.7, 1.5, 0.0]])


def drive(tracker: Tracker3D, frames: int, score: float = 5.0, start: float = 0.0):
    """A car moving +0.5 m per frame along x, detected every frame."""
    return [tracker.update(Frame3D(car(start + 0.5 * t), np.array([score]))) for t in range(frames)]


def test_coasted_tracks_are_reported_with_their_predicted_box_for_short_gaps():
    shown = {}
    for frames in (0, 1):
        tracker = Tracker3D(Tracker3DConfig(coast_output_frames=frames))
        drive(tracker, 6)
        gap = [tracker.update(NONE) for _ in range(2)]
        shown[frames] = [out.track_id.tolist() for out in gap]
        if frames:
            assert gap[0].det_index.tolist() == [-1]
            # the predicted box keeps moving: the velocity was learnt from the six frames
            assert gap[0].boxes[0, 0] > 2.5 + 0.3
    assert shown == {0: [[], []], 1: [[1], []]}


def test_coasting_needs_a_confident_track():
    config = Tracker3DConfig(coast_output_frames=2, coast_min_confidence=6.0)
    tracker = Tracker3D(config)
    drive(tracker, 4)  # confidence 5 < 6
    assert tracker.update(NONE).track_id.tolist() == []
    assert len(tracker) == 1


def test_output_min_confidence_hides_tracks_living_on_weak_detections():
    config = Tracker3DConfig(output_min_confidence=2.0, confidence_momentum=0.5)
    tracker = Tracker3D(config)
    shown = [out.track_id.tolist() for out in drive(tracker, 2, score=5.0)]
    # low-stage detections (score 0 < high_score 2): confidence 2.5, then 1.25, 0.625
    shown += [out.track_id.tolist() for out in drive(tracker, 3, score=0.0, start=1.0)]
    assert shown == [[1], [1], [1], [], []]
    assert tracker._conf == pytest.approx([0.625])
    back = drive(tracker, 1, score=8.0, start=2.5)  # confidence 4.3: the same track again
    assert back[0].track_id.tolist() == [1]


def test_low_scoring_detections_move_the_state_less():
    moved = {}
    for slope in (0.0, 1.0):
        tracker = Tracker3D(Tracker3DConfig(measurement_std_per_logit=slope))
        drive(tracker, 3, score=5.0, start=0.0)
        x = tracker.track_boxes[0, 0]
        tracker.update(Frame3D(car(x + 1.0), np.array([0.0])))  # 2 logits below high_score
        moved[slope] = tracker.track_boxes[0, 0] - x
    assert 0 < moved[1.0] < moved[0.0]


def test_kalman_std_scale_of_one_changes_nothing():
    k = KalmanFilter3D(np.ones(7), 3.0, np.full(7, 0.1), 0.2, np.full(7, 0.3))
    mean, cov = k.initiate(car(0.0))
    mean, cov = k.predict(mean, cov)
    plain = k.update(mean, cov, car(1.0))
    scaled = k.update(mean, cov, car(1.0), np.ones(1))
    for a, b in zip(plain, scaled, strict=True):
        np.testing.assert_allclose(a, b)


def test_older_confirmed_tracks_coast_longer():
    lived = {}
    for per_hit in (0.0, 0.5):
        config = Tracker3DConfig(max_age=1, max_age_per_hit=per_hit, max_age_cap=3)
        tracker = Tracker3D(config)
        drive(tracker, 8)  # 8 hits: 1 + 4 frames, capped at 3
        gaps = 0
        while len(tracker):
            tracker.update(NONE)
            gaps += 1
        lived[per_hit] = gaps
    assert lived == {0.0: 2, 0.5: 4}


def test_option_validation():
    for bad in (
        {"max_age_per_hit": -1.0},
        {"coast_output_frames": -1},
        {"confidence_momentum": 1.0},
        {"measurement_std_per_logit": -0.5},
    ):
        with pytest.raises(PolyceptaError):
            Tracker3DConfig(**bad)
    nan = float("nan")
    for bad, message in (
        ({"high_score": nan, "new_track_score": nan}, "high_score, new_track_score: not a number"),
        ({"max_age_per_hit": nan}, "max_age_per_hit: not a number"),
        ({"init_position_std": -1.0}, "init_position_std: standard deviations must be"),
        ({"process_yaw_std": float("inf")}, "process_yaw_std: standard deviations must be"),
    ):
        with pytest.raises(PolyceptaError, match=message):
            Tracker3DConfig(**bad)
    with pytest.raises(PolyceptaError, match="fusion2d match_iou: not a number"):
        Fusion2DConfig(match_iou=nan)
    Tracker3DConfig(coast_min_confidence=float("-inf"))  # -inf is "no threshold", allowed


@pytest.mark.parametrize("cls", [Tracker3DConfig, Fusion2DConfig])
def test_every_config_field_has_help(cls):
    texts = field_help(cls)
    assert [f.name for f in dataclasses.fields(cls) if not texts.get(f.name)] == []
