"""Camera-motion compensation: the estimate on shifted images, the Kalman warp, the tracker."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from polycepta.structures import PolyceptaError
from polycepta.tracking.camera_motion import (
    CameraMotionConfig,
    PrecomputedMotion,
    SparseFlowMotion,
    warp_states,
)
from polycepta.tracking.config import TrackerConfig
from polycepta.tracking.kalman import KalmanFilter, xyxy_to_xyah
from polycepta.tracking.tracker import Tracker


def textured(height=240, width=320, seed=0) -> np.ndarray:
    """A blurred random texture (corners everywhere), (H, W, 3) uint8."""
    import cv2

    rng = np.random.default_rng(seed)
    base = rng.integers(0, 256, (height, width)).astype(np.uint8)
    base = cv2.GaussianBlur(base, (5, 5), 1.5)
    return np.repeat(base[:, :, None], 3, axis=2)


def test_sparse_flow_recovers_a_known_shift():
    image = textured(260, 360)
    before, after = image[10:250, 10:330], image[10 - 4 : 250 - 4, 10 - 6 : 330 - 6]
    motion = SparseFlowMotion(CameraMotionConfig(width=320, max_corners=600))
    np.testing.assert_array_equal(motion.estimate(before), np.eye(2, 3))  # first frame
    affine = motion.estimate(after)
    # Content moved right by 6 and down by 4 pixels.
    np.testing.assert_allclose(affine[:, 2], [6.0, 4.0], atol=0.3)
    np.testing.assert_allclose(affine[:, :2], np.eye(2), atol=0.01)


def test_shift_is_given_in_box_pixels_for_a_reduced_frame():
    image = textured(260, 360)
    before, after = image[10:250, 10:330], image[6:246, 4:324]
    motion = SparseFlowMotion(CameraMotionConfig(width=320, max_corners=600))
    motion.estimate(before, frame_scale=0.5)
    affine = motion.estimate(after, frame_scale=0.5)  # frames at half the boxes' size
    np.testing.assert_allclose(affine[:, 2], [12.0, 8.0], atol=0.6)


def test_sparse_flow_recovers_the_synthetic_pan():
    """The generator's panning camera says exactly what the estimate should recover."""
    from polycepta.data.synthetic import render_sequence
    from polycepta.data.synthetic_config import camera_offset, panning_scenario

    config = dataclasses.replace(panning_scenario(0), n_frames=40)
    frames, _, det = render_sequence(config)
    motion = SparseFlowMotion()
    shifts = [motion.estimate(image, 1.0, det.detections(f)[:, :4]) for f, image in frames]
    shifts = np.array(shifts)[1:, 0, 2]
    offset = camera_offset(config)
    truth = offset[:-1] - offset[1:]
    assert np.abs(truth).max() > 5  # the camera does move
    assert np.median(np.abs(shifts - truth)) < 0.3
    assert np.abs(shifts - truth).max() < 1.5


def test_features_inside_detections_are_not_used():
    """A box covering the moving part of the image: the background alone says 'still'."""
    image = textured(240, 320)
    moved = image.copy()
    moved[40:200, 60:260] = np.roll(image[40:200, 60:260], 5, axis=1)  # an object moves
    boxes = np.array([[50.0, 30.0, 270.0, 210.0]])
    motion = SparseFlowMotion(CameraMotionConfig(width=320, max_corners=600))
    motion.estimate(image, 1.0, boxes)
    np.testing.assert_allclose(motion.estimate(moved, 1.0, boxes)[:, 2], [0.0, 0.0], atol=0.2)


def test_flat_frames_are_not_moved():
    motion = SparseFlowMotion()
    flat = np.full((120, 160, 3), 90, np.uint8)
    motion.estimate(flat)
    np.testing.assert_array_equal(motion.estimate(flat), np.eye(2, 3))


def test_warp_moves_centres_velocities_and_heights():
    kf = KalmanFilter()
    mean, cov = kf.initiate(xyxy_to_xyah(np.array([[10.0, 20.0, 30.0, 60.0]])))
    mean[0, 4:6] = [1.0, 2.0]
    angle = np.pi / 2
    rot = 2.0 * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    affine = np.concatenate([rot, [[5.0], [7.0]]], axis=1)
    warped, warped_cov = warp_states(mean, cov, affine)
    np.testing.assert_allclose(warped[0, :2], rot @ [20.0, 40.0] + [5.0, 7.0])
    np.testing.assert_allclose(warped[0, 4:6], rot @ [1.0, 2.0])
    assert warped[0, 3] == pytest.approx(80.0) and warped[0, 2] == pytest.approx(0.5)
    assert np.allclose(warped_cov, warped_cov.transpose(0, 2, 1))
    assert warped_cov[0, 3, 3] == pytest.approx(4.0 * cov[0, 3, 3])


def test_tracker_follows_a_panning_camera_that_motion_alone_loses():
    """A still person, the camera panning 12 px a frame: with compensation the track's
    prediction moves with the image and keeps its id through a missed frame."""
    box = np.array([100.0, 50.0, 120.0, 100.0])

    def run(affine_per_frame):
        tracker = Tracker(
            TrackerConfig(), frame_rate=10.0, camera_motion=PrecomputedMotion(affine_per_frame)
        )
        ids = []
        for t in range(8):
            shifted = box + 12.0 * t * np.array([1, 0, 1, 0])
            dets = np.zeros((0, 5)) if t in (4, 5) else np.array([[*shifted, 0.9]])
            ids.append(tracker.update(dets)[:, 4].astype(int).tolist())
        return ids

    pan = np.tile(np.array([[1.0, 0.0, 12.0], [0.0, 1.0, 0.0]]), (8, 1, 1))
    assert run(pan) == [[1], [1], [1], [1], [], [], [1], [1]]
    still = np.tile(np.eye(2, 3), (8, 1, 1))
    assert all(1 not in ids for ids in run(still)[6:])  # uncompensated: lost after the gap


def test_precomputed_motion_replays_and_resets():
    affines = np.stack([np.eye(2, 3), np.array([[1, 0, 3.0], [0, 1, 0]])])
    motion = PrecomputedMotion(affines)
    assert motion.estimate()[0, 2] == 0 and motion.estimate()[0, 2] == 3.0
    np.testing.assert_array_equal(motion.estimate(), np.eye(2, 3))  # past the end
    motion.reset()
    assert motion.estimate()[0, 2] == 0


def test_tracker_with_compensation_needs_every_image():
    assert Tracker(TrackerConfig(camera_motion="sparse")).needs_every_image
    assert not Tracker(TrackerConfig()).needs_image


def test_followed_corners_recover_a_steady_pan():
    """Corners followed from frame to frame (no fresh detection while half remain) measure
    every step of a 3 px a frame pan as re-detecting them does."""
    image = textured(300, 420)
    frames = [image[30:270, 60 - 3 * t : 380 - 3 * t] for t in range(12)]  # content moves right
    for follow in (0.5, None):
        motion = SparseFlowMotion(CameraMotionConfig(follow=follow))
        shifts = np.array([motion.estimate(f)[:, 2] for f in frames])[1:]
        np.testing.assert_allclose(shifts, np.tile([3.0, 0.0], (11, 1)), atol=0.2)


def test_the_default_flow_follows_fast_pans_and_no_faster():
    """9-pixel windows on a pyramid of 2 levels above the 320-px frame follow up to about
    4 * (1 + 2 + 4) = 28 reduced pixels a frame (the moving MOT16 cuts: at most 7.2); at 40
    too few corners agree, and the frame counts as not moved rather than wrongly shifted."""
    image = textured(300, 400)
    before = image[30:270, 40:360]
    for dx, expected in ((24, 24.0), (40, 0.0)):
        motion = SparseFlowMotion()
        motion.estimate(before)
        shift = motion.estimate(image[30 - 6 : 270 - 6, 40 - dx : 360 - dx])[:, 2]
        np.testing.assert_allclose(shift, [expected, 6.0 if expected else 0.0], atol=0.2)


def test_bad_camera_motion_settings_are_refused():
    with pytest.raises(PolyceptaError, match="camera_motion"):
        TrackerConfig(camera_motion="ecc2")
    with pytest.raises(PolyceptaError, match="quality"):
        CameraMotionConfig(quality=1.5)
    with pytest.raises(PolyceptaError, match="window"):
        CameraMotionConfig(window=2)
    with pytest.raises(PolyceptaError, match="follow"):
        CameraMotionConfig(follow=0.0)


def test_a_static_cameras_wander_counts_as_no_motion():
    from polycepta.tracking.camera_motion import largest_shift

    image = textured(240, 320)
    motion = SparseFlowMotion(CameraMotionConfig(width=320, max_corners=600))
    motion.estimate(image)
    still = motion.estimate(np.clip(image.astype(int) + 1, 0, 255).astype(np.uint8))
    np.testing.assert_array_equal(still, np.eye(2, 3))
    rotation = np.array([[np.cos(1e-3), -np.sin(1e-3), 0.0], [np.sin(1e-3), np.cos(1e-3), 0.0]])
    assert largest_shift(rotation, np.array([400.0, 300.0])) == pytest.approx(0.5, abs=0.01)
