"""Online calibration of appearance cosines (polycepta.tracking.calibration)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from polycepta.tracking.calibration import CalibrationConfig, SimilarityCalibration


def test_prior_moments_and_the_midpoint_of_equal_populations():
    cal = SimilarityCalibration(
        CalibrationConfig(same_mean=0.8, same_sd=0.1, diff_mean=0.2, diff_sd=0.1)
    )
    np.testing.assert_allclose(cal.moments(), [[0.8, 0.1], [0.2, 0.1]])
    # Equal spreads: the posterior is 1/2 half way and sigmoid of the log-likelihood ratio
    # elsewhere: at s = 0.6, log odds = (-(0.2/0.1)^2 + (0.4/0.1)^2) / 2 = 6.
    p = cal.probability(np.array([[0.5, 0.6]]))
    np.testing.assert_allclose(p, [[0.5, 1 / (1 + np.exp(-6.0))]])


def test_observing_a_frame_moves_the_populations_by_its_pairs():
    cal = SimilarityCalibration(
        CalibrationConfig(same_mean=0.8, same_sd=0.1, diff_mean=0.2, diff_sd=0.1, prior_count=1.0)
    )
    iou = np.array([[0.9, 0.0], [0.0, 0.7]])
    sim = np.array([[0.6, 0.5], [0.3, 0.6]])
    cal.observe(sim, iou, np.ones((2, 2), bool))
    (mu_same, _), (mu_diff, _) = cal.moments()
    assert mu_same == pytest.approx((0.8 + 0.6 + 0.6) / 3)  # two mutual best overlaps
    assert mu_diff == pytest.approx((0.2 + 0.5 + 0.3) / 3)  # two pairs that do not overlap
    cal.reset()
    np.testing.assert_allclose(cal.moments()[:, 0], [0.8, 0.2])


def test_weak_or_invalid_pairs_teach_nothing():
    cal = SimilarityCalibration()
    before = cal.moments()
    iou = np.array([[0.5, 0.2]])  # best overlap under same_iou; no pair without overlap
    cal.observe(np.array([[0.9, 0.1]]), iou, np.ones((1, 2), bool))
    cal.observe(np.array([[0.9, 0.1]]), np.array([[0.9, 0.0]]), np.zeros((1, 2), bool))
    np.testing.assert_array_equal(cal.moments(), before)


@given(st.lists(st.floats(-1, 1), min_size=1, max_size=20))
def test_probability_is_a_probability(values):
    p = SimilarityCalibration().probability(np.array([values]))
    assert ((p > 0) & (p < 1)).all()


def test_tracker_with_calibration_runs_and_resets():
    from polycepta.tracking.config import FusionConfig, TrackerConfig
    from polycepta.tracking.tracker import Tracker

    tracker = Tracker(TrackerConfig(fusion=FusionConfig(calibrate=True)))
    prior = tracker.calibration.moments()
    tracker.calibration.observe(np.array([[0.1]]), np.array([[0.9]]), np.ones((1, 1), bool))
    assert tracker.calibration.moments()[0, 0] < prior[0, 0]
    tracker.reset()  # a new sequence starts from the prior again
    np.testing.assert_array_equal(tracker.calibration.moments(), prior)
    assert Tracker(TrackerConfig(reidentify_chi2=None)).calibration is None
