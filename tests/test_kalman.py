"""The batched Kalman filter against hand-computed values and a plain per-track filter."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from polycepta.tracking.kalman import KalmanFilter, xyah_to_xyxy, xyxy_to_xyah

SWP, SWV = 1.0 / 20, 1.0 / 160


def test_initiate_hand_values():
    kf = KalmanFilter(SWP, SWV)
    mean, cov = kf.initiate(np.array([[10.0, 20.0, 0.5, 100.0]]))
    np.testing.assert_array_equal(mean, [[10, 20, 0.5, 100, 0, 0, 0, 0]])
    # std: 2 * h / 20 = 10 for positions, 10 * h / 160 = 6.25 for velocities.
    expected = np.diag([100.0, 100.0, 1e-4, 100.0, 39.0625, 39.0625, 1e-10, 39.0625])
    np.testing.assert_allclose(cov[0], expected, rtol=1e-12)


def test_predict_hand_values():
    kf = KalmanFilter(SWP, SWV)
    mean, cov = kf.initiate(np.array([[10.0, 20.0, 0.5, 100.0]]))
    mean[0, 4:] = [3.0, -2.0, 0.0, 1.0]
    mean, cov = kf.predict(mean, cov)
    np.testing.assert_allclose(mean[0], [13, 18, 0.5, 101, 3, -2, 0, 1])
    # x: P_xx + P_vv + q_x = 100 + 39.0625 + (100 / 20)^2; the process noise uses the height
    # before the step (100), as ByteTrack does.
    assert cov[0, 0, 0] == pytest.approx(100 + 39.0625 + 25)
    assert cov[0, 0, 4] == pytest.approx(39.0625)
    assert cov[0, 4, 4] == pytest.approx(39.0625 + (100 / 160) ** 2)
    assert cov[0, 2, 2] == pytest.approx(1e-4 + 1e-10 + 1e-4)


def test_update_gain_by_hand():
    kf = KalmanFilter(SWP, SWV)
    mean, cov = kf.initiate(np.array([[10.0, 20.0, 0.5, 100.0]]))
    mean, cov = kf.predict(mean, cov)
    z = np.array([[14.0, 20.0, 0.5, 100.0]])
    new_mean, new_cov = kf.update(mean, cov, z)
    # The covariance is block-diagonal per coordinate, so x and vx form a 2x2 problem:
    # S = P_xx + r with r = (h / 20)^2, gain = [P_xx, P_x,vx] / S.
    p_xx, p_xv, p_vv = 164.0625, 39.0625, 39.453125
    s = p_xx + 25.0
    k_x, k_v = p_xx / s, p_xv / s
    assert new_mean[0, 0] == pytest.approx(10 + 4 * k_x)
    assert new_mean[0, 4] == pytest.approx(4 * k_v)
    assert new_mean[0, 1] == pytest.approx(20.0)
    assert new_cov[0, 0, 0] == pytest.approx(p_xx - k_x * p_xx)
    assert new_cov[0, 4, 4] == pytest.approx(p_vv - k_v * p_xv)
    assert new_cov[0, 0, 4] == pytest.approx(p_xv - k_x * p_xv)


def _reference_step(mean, cov, z, swp, swv):
    """One predict + update of a single track with explicit matrices and an inverse."""
    f = np.eye(8)
    f[:4, 4:] = np.eye(4)
    h_mat = np.eye(4, 8)
    h = mean[3]
    q = np.diag(np.square([swp * h, swp * h, 1e-2, swp * h, swv * h, swv * h, 1e-5, swv * h]))
    mean = f @ mean
    cov = f @ cov @ f.T + q
    h = mean[3]
    r = np.diag(np.square([swp * h, swp * h, 1e-1, swp * h]))
    s = h_mat @ cov @ h_mat.T + r
    gain = cov @ h_mat.T @ np.linalg.inv(s)
    return mean + gain @ (z - h_mat @ mean), cov - gain @ s @ gain.T


def test_batch_equals_per_track_reference():
    rng = np.random.default_rng(0)
    k = 7
    xyah = np.column_stack(
        [rng.uniform(0, 1000, (k, 2)), rng.uniform(0.3, 0.6, k), rng.uniform(30, 300, k)]
    )
    kf = KalmanFilter(SWP, SWV)
    mean, cov = kf.initiate(xyah)
    mean[:, 4:] = rng.normal(0, 2, (k, 4))
    ref = [(mean[i].copy(), cov[i].copy()) for i in range(k)]
    for _ in range(4):
        z = mean[:, :4] + rng.normal(0, 3, (k, 4)) * [1, 1, 0.01, 1]
        mean, cov = kf.predict(mean, cov)
        mean, cov = kf.update(mean, cov, z)
        ref = [_reference_step(m, c, z[i], SWP, SWV) for i, (m, c) in enumerate(ref)]
    np.testing.assert_allclose(mean, np.stack([m for m, _ in ref]), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(cov, np.stack([c for _, c in ref]), rtol=1e-9, atol=1e-12)


def test_empty_batches():
    kf = KalmanFilter()
    mean, cov = kf.initiate(np.zeros((0, 4)))
    assert mean.shape == (0, 8) and cov.shape == (0, 8, 8)
    mean, cov = kf.predict(mean, cov)
    mean, cov = kf.update(mean, cov, np.zeros((0, 4)))
    assert mean.shape == (0, 8) and cov.shape == (0, 8, 8)


def test_update_pulls_towards_measurement_and_shrinks_uncertainty():
    kf = KalmanFilter()
    mean, cov = kf.initiate(np.array([[50.0, 50.0, 0.5, 80.0]]))
    mean, cov = kf.predict(mean, cov)
    new_mean, new_cov = kf.update(mean, cov, np.array([[60.0, 50.0, 0.5, 80.0]]))
    assert 50.0 < new_mean[0, 0] < 60.0
    assert np.all(np.diag(new_cov[0])[:4] < np.diag(cov[0])[:4])


boxes = st.tuples(
    st.floats(-500, 500), st.floats(-500, 500), st.floats(1, 400), st.floats(1, 400)
).map(lambda t: [t[0], t[1], t[0] + t[2], t[1] + t[3]])


@settings(max_examples=50, deadline=None)
@given(st.lists(boxes, min_size=1, max_size=5))
def test_box_conversion_round_trip(box_list):
    xyxy = np.array(box_list)
    np.testing.assert_allclose(xyah_to_xyxy(xyxy_to_xyah(xyxy)), xyxy, atol=1e-8)
