"""KITTI 3D inputs, box geometry, 3D costs and the 3D Kalman filter, on hand-made values."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from polycepta.io.kitti3d import (
    read_calibration,
    read_detections_2d,
    read_detections_3d,
    read_poses,
    read_seqmap,
    wrap_angle,
)
from polycepta.structures import InputError
from polycepta.tracking3d.boxes import (
    FrameView,
    invert_pose,
    observation_angle,
    project_to_image,
    transform_boxes,
)
from polycepta.tracking3d.cost3d import (
    centre_distance,
    convex_hull_area,
    giou_3d,
    giou_bev,
    iou_3d,
    iou_bev,
    trajectory_cost,
)
from polycepta.tracking3d.kalman3d import KalmanFilter3D, aligned_yaw, states_to_boxes

DET3D = """0 Car -1 -1 -8.0644 718.39 179.82 857.01 280 1.52 1.60 3.86 3.00 1.67 13.17 -7.8461 7.34
0 Pedestrian -1 -1 0.1 10 20 30 80 1.7 0.6 0.8 1.0 1.6 9.0 0.5 3.0
1 Car -1 -1 1.83 384.36 191.23 463.42 244.37 1.51 1.59 3.76 -6.08 2.17 23.79 1.5839 10.3
"""
CALIB = """P0: 1 0 0 0 0 1 0 0 0 0 1 0
P2: 700 0 600 0 0 700 180 0 0 0 1 0
R0_rect: 1 0 0 0 1 0 0 0 1
Tr_velo_to_cam: 0 -1 0 0 0 0 -1 0 1 0 0 -0.27
Tr_imu_to_velo: 1 0 0 0 0 1 0 0 0 0 1 0
"""
P2 = np.array([[700.0, 0, 600, 0], [0, 700, 180, 0], [0, 0, 1, 0]])


def write(tmp_path: Path, text: str, name: str = "0000.txt") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def error_of(call, *args) -> str:
    with pytest.raises(InputError) as caught:
        call(*args)
    return str(caught.value)


# --- readers -------------------------------------------------------------------------------


def test_detections_3d_fields_and_wrapped_angles(tmp_path):
    det = read_detections_3d(write(tmp_path, DET3D))
    np.testing.assert_array_equal(det.frame, [0, 1])  # Car only by default
    # h w l x y z ry -> x y z l w h yaw; -7.8461 (VirConv/PV-RCNN's -2 pi offset) is wrapped
    np.testing.assert_allclose(
        det.boxes[0], [3.0, 1.67, 13.17, 3.86, 1.60, 1.52, -7.8461 + 2 * np.pi]
    )
    np.testing.assert_allclose(det.alpha[0], -8.0644 + 2 * np.pi)
    np.testing.assert_allclose(det.score, [7.34, 10.3])
    np.testing.assert_allclose(det.box2d[1], [384.36, 191.23, 463.42, 244.37])
    assert len(read_detections_3d(write(tmp_path, DET3D), None).frame) == 3
    np.testing.assert_array_equal(det.rows_at(1), [1])


def test_wrap_angle_range():
    angles = wrap_angle(np.array([-np.pi, np.pi, 3 * np.pi / 2, -2 * np.pi - 0.1, 0.2]))
    np.testing.assert_allclose(angles, [-np.pi, -np.pi, -np.pi / 2, -0.1, 0.2])
    assert (angles >= -np.pi).all() and (angles < np.pi).all()


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("0 Car -1 -1 0 1 2 3 4 1 1 1 0 0 5 0", "17"),  # one field short
        ("0 Car -1 -1 0 1 2 3 4 1 -1 1 0 0 5 0 1", "box size h w l must be > 0"),
        ("0 Car -1 -1 0 1 2 3 4 1 1 1 0 0 5 zero 1", "column 16: expected a number"),
        ("-1 Car -1 -1 0 1 2 3 4 1 1 1 0 0 5 0 1", "frame must be >= 0"),
        ("0.5 Car -1 -1 0 1 2 3 4 1 1 1 0 0 5 0 1", "frame must be an integer"),
    ],
)
def test_detections_3d_errors_name_file_and_line(tmp_path, line, message):
    path = write(tmp_path, DET3D + "\n" + line + "\n")
    text = error_of(read_detections_3d, path)
    assert text.startswith(f"{path}:5:") and message in text


def test_calibration(tmp_path):
    calib = read_calibration(write(tmp_path, CALIB))
    np.testing.assert_array_equal(calib.P2, P2)
    np.testing.assert_array_equal(calib.R0_rect, np.eye(3))
    assert calib.Tr_velo_to_cam.shape == (3, 4) and calib.Tr_velo_to_cam[2, 3] == -0.27
    # the tracking devkit's spellings
    alias = CALIB.replace("R0_rect", "R_rect").replace("Tr_velo_to_cam", "Tr_velo_cam")
    np.testing.assert_array_equal(read_calibration(write(tmp_path, alias, "a.txt")).P2, P2)


def test_calibration_errors(tmp_path):
    path = write(tmp_path, CALIB.replace("P2: 700 0 600 0", "P2: 700 0 600"))
    assert error_of(read_calibration, path) == f"{path}:2: P2 needs 12 numbers, got 11"
    path = write(tmp_path, CALIB.replace("R0_rect: 1 0 0", "R0_rect: 1 x 0"))
    assert error_of(read_calibration, path).startswith(f"{path}:3:")
    path = write(tmp_path, "P2: " + " ".join(["1"] * 12) + "\n")
    assert "missing calibration keys R0_rect, Tr_velo_to_cam" in error_of(read_calibration, path)
    path = write(tmp_path, "P2 1 2 3\n")
    assert error_of(read_calibration, path).startswith(f"{path}:1: expected 'KEY: numbers'")


def test_poses(tmp_path):
    c, s = np.cos(0.3), np.sin(0.3)
    text = "1 0 0 0 0 1 0 0 0 0 1 0\n" + f"{c} 0 {s} 1 0 1 0 2 {-s} 0 {c} 3\n"
    poses = read_poses(write(tmp_path, text))
    assert poses.shape == (2, 4, 4)
    np.testing.assert_allclose(poses[1, :3, 3], [1, 2, 3])
    np.testing.assert_allclose(poses[1, 3], [0, 0, 0, 1])
    bad = write(tmp_path, text + "2 0 0 0 0 1 0 0 0 0 1 0\n", "b.txt")
    assert error_of(read_poses, bad).startswith(f"{bad}:3: the 3x3 part is not a rotation")
    short = write(tmp_path, "1 0 0 0 0 1 0 0 0 0 1\n", "c.txt")
    assert error_of(read_poses, short).startswith(f"{short}:1: 11 columns")


def test_detections_2d(tmp_path):
    path = write(tmp_path, "1,10,20,30,60,0.9\n0,1.5,2,3,4,0.2\n")
    frame, boxes, score = read_detections_2d(path)
    np.testing.assert_array_equal(frame, [0, 1])
    np.testing.assert_allclose(boxes[0], [1.5, 2, 3, 4])
    np.testing.assert_allclose(score, [0.2, 0.9])
    bad = write(tmp_path, "0,1,2,3,4,0.5\n0,5,2,3,4,0.5\n", "b.txt")
    assert error_of(read_detections_2d, bad).startswith(f"{bad}:2: box needs x2 > x1")


def test_seqmap(tmp_path):
    assert read_seqmap(write(tmp_path, "0001 empty 000000 000447\n6 empty 000000 000270\n")) == {
        "0001": 447,
        "0006": 270,
    }
    bad = write(tmp_path, "0001 empty 000000\n", "b.txt")
    assert error_of(read_seqmap, bad).startswith(f"{bad}:1:")


# --- geometry ------------------------------------------------------------------------------


def test_projection_hand_computed():
    # corners x in [-1, 1], y in [-1, 1] (bottom at y = 1, h = 2), z in [9, 11]; the extremes
    # are on the near face z = 9: u = 600 +- 700 / 9, v = 180 +- 700 / 9.
    box = np.array([[0.0, 1.0, 10.0, 2.0, 2.0, 2.0, 0.0]])
    box2d, valid = project_to_image(box, P2, (1242, 375))
    d = 700 / 9
    np.testing.assert_allclose(box2d[0], [600 - d, 180 - d, 600 + d, 180 + d])
    assert valid[0]
    # clipped to [0, width - 1] x [0, height - 1]
    box2d, _ = project_to_image(np.array([[6.0, 1.0, 10.0, 2.0, 2.0, 2.0, 0.0]]), P2, (1000, 375))
    assert box2d[0, 2] == 999.0
    # behind the camera: invalid; straddling it: clipped at the near plane, still valid
    behind = np.array([[0.0, 1.0, -5.0, 2.0, 2.0, 2.0, 0.0], [2.0, 1.0, 0.5, 4.0, 2.0, 2.0, 0.0]])
    _, valid = project_to_image(behind, P2, (1242, 375))
    np.testing.assert_array_equal(valid, [False, True])


def test_transform_and_alpha():
    c, s = np.cos(0.5), np.sin(0.5)
    pose = np.eye(4)
    pose[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]  # a turn of the camera by 0.5 about y
    pose[:3, 3] = [1.0, 0.0, 2.0]
    box = np.array([[0.0, 1.5, 10.0, 4.0, 1.8, 1.5, 0.25]])
    world = transform_boxes(box, pose)
    np.testing.assert_allclose(world[0, :3], [1 + 10 * s, 1.5, 2 + 10 * c])
    np.testing.assert_allclose(world[0, 6], 0.75)  # headings add up
    np.testing.assert_allclose(world[0, 3:6], box[0, 3:6])
    np.testing.assert_allclose(transform_boxes(world, invert_pose(pose)), box, atol=1e-12)
    view = FrameView(pose, P2, (1242, 375))
    np.testing.assert_allclose(view.to_camera(view.to_tracking(box)), box, atol=1e-12)
    # alpha = ry - atan2(x, z) (a row of the PointRCNN files: -2.0107)
    row = np.array([[2.9312, 1.6089, 6.4281, 4.4501, 1.6824, 1.5206, -1.5828]])
    np.testing.assert_allclose(observation_angle(row), [-2.0107], atol=2e-4)


# --- costs ---------------------------------------------------------------------------------

CAR = np.array([0.0, 1.0, 0.0, 4.0, 2.0, 1.5, 0.0])


def test_iou_identical_disjoint_and_hand_cases():
    others = np.array(
        [
            CAR,
            CAR + np.array([10, 0, 0, 0, 0, 0, 0]),  # disjoint
            CAR + np.array([1, 0, 0, 0, 0, 0, 0]),  # shifted 1 m along its length: 6 / 10
            CAR + np.array([0, 0, 0, 0, 0, 0, np.pi / 2]),  # crossed: 2 x 2 = 4 of 8 + 8 - 4
            CAR
            + np.array([0, 0.75, 0, 0, 0, 0, 0]),  # 0.75 m lower: same footprint, half the height
        ]
    )
    np.testing.assert_allclose(iou_bev(CAR[None], others)[0], [1, 0, 0.6, 1 / 3, 1], atol=1e-12)
    np.testing.assert_allclose(iou_3d(CAR[None], others)[0], [1, 0, 0.6, 1 / 3, 1 / 3], atol=1e-12)


def test_rotated_iou_hand_computed():
    # A 2 x 2 square and the same square turned by 45 degrees: the overlap is a regular
    # octagon of inradius 1, area 8 (sqrt 2 - 1); IoU = area / (8 - area).
    square = np.array([[0.0, 0, 0, 2, 2, 1, 0], [0.0, 0, 0, 2, 2, 1, np.pi / 4]])
    octagon = 8 * (np.sqrt(2) - 1)
    np.testing.assert_allclose(iou_bev(square[:1], square[1:]), [[octagon / (8 - octagon)]])


def test_giou_hand_computed():
    # CAR's footprint is [-2, 2] x [-1, 1] (x, z), 1.5 m high.
    others = np.array(
        [
            CAR,
            CAR + np.array([10, 0, 0, 0, 0, 0, 0]),  # disjoint: hull 14 x 2 = 28, union 16
            CAR + np.array([1, 0, 0, 0, 0, 0, 0]),  # IoU 0.6, hull = union = 5 x 2
            # crossed: IoU 1/3, union 12, hull = 4 x 4 square less four unit triangles = 14
            CAR + np.array([0, 0, 0, 0, 0, 0, np.pi / 2]),
            # touching at the corner (2, 1): union 16, hull the hexagon (-2,-1) (2,-1) (6,1)
            # (6,3) (2,3) (-2,1) of area 24
            CAR + np.array([4, 0, 2, 0, 0, 0, 0]),
            CAR + np.array([0, 0.75, 0, 0, 0, 0, 0]),  # 0.75 m lower
        ]
    )
    bev = [1, -12 / 28, 0.6, 1 / 3 - 2 / 14, -8 / 24, 1]
    np.testing.assert_allclose(giou_bev(CAR[None], others)[0], bev, atol=1e-12)
    # 3D: the lower box overlaps half the height: IoU 6 / 18 = 1/3, and the hull (8 x 2.25 =
    # 18) equals the union; the others have the same heights, so their 3D GIoU is the BEV one
    np.testing.assert_allclose(giou_3d(CAR[None], others)[0], [*bev[:5], 1 / 3], atol=1e-12)
    # beyond the reach a pair is not scored: -1, cost 2
    np.testing.assert_allclose(giou_bev(CAR[None], others[:2], reach=5.0), [[1, -1]])
    np.testing.assert_allclose(
        trajectory_cost("giou_3d", CAR[None], others[:3], reach=5.0), [[0, 2, 0.4]], atol=1e-12
    )
    # pairs whose IoU is at or below the floor are skipped (GIoU <= IoU)
    np.testing.assert_allclose(giou_bev(CAR[None], others[:3], floor=0.0), [[1, -1, 0.6]])
    assert giou_3d(np.zeros((0, 7)), others).shape == (0, 6)


def test_convex_hull_area_with_collinear_and_repeated_points():
    points = np.array([[[0, 0], [1, 0], [2, 0], [2, 1], [0, 1], [0, 0], [1, 1], [1, 0.5]]], float)
    np.testing.assert_allclose(convex_hull_area(points), [2.0])
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(1, 8, 2))
    # random points against a monotone-chain hull
    p = sorted(map(tuple, pts[0]))

    def half(seq):
        out = []
        for q in seq:
            while (
                len(out) >= 2
                and (
                    (out[-1][0] - out[-2][0]) * (q[1] - out[-2][1])
                    - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])
                )
                <= 0
            ):
                out.pop()
            out.append(q)
        return out[:-1]

    hull = np.array(half(p) + half(p[::-1]))
    area = 0.5 * abs(
        np.dot(hull[:, 0], np.roll(hull[:, 1], -1)) - np.dot(hull[:, 1], np.roll(hull[:, 0], -1))
    )
    np.testing.assert_allclose(convex_hull_area(pts), [area])


def test_centre_distance_and_costs():
    b = np.array([CAR, CAR + np.array([3, 0, 4, 0, 0, 0, 0])])
    np.testing.assert_allclose(centre_distance(CAR[None], b), [[0, 5]])
    np.testing.assert_allclose(trajectory_cost("iou_bev", CAR[None], b[:1]), [[0]], atol=1e-12)
    assert trajectory_cost("dist", np.zeros((0, 7)), b).shape == (0, 2)
    assert iou_3d(np.zeros((0, 7)), b).shape == (0, 2)
    with pytest.raises(ValueError, match="unknown 3D cost"):
        trajectory_cost("giou", CAR[None], b)


# --- Kalman --------------------------------------------------------------------------------


def unit_filter() -> KalmanFilter3D:
    """Initial std 1 (velocity 2), no process noise, measurement std 1: easy hand numbers."""
    return KalmanFilter3D(np.ones(7), 2.0, np.zeros(7), 0.0, np.ones(7))


def test_kalman_predict_update_hand_computed():
    kf = unit_filter()
    mean, cov = kf.initiate(CAR[None])
    np.testing.assert_allclose(states_to_boxes(mean), CAR[None])
    mean, cov = kf.predict(mean, cov)
    # P_xx = 1 + 4 = 5, P_xv = P_vv = 4
    assert cov[0, 0, 0] == 5 and cov[0, 0, 7] == 4 and cov[0, 7, 7] == 4
    z = CAR + np.array([6, 0, 0, 0, 0, 0, 0])
    mean, cov = kf.update(mean, cov, z[None])
    # S = 5 + 1 = 6: K_x = 5/6, K_v = 4/6; innovation 6 -> x = 5, vx = 4
    np.testing.assert_allclose(mean[0, [0, 7]], [5, 4])
    np.testing.assert_allclose(cov[0, 0, 0], 5 - 25 / 6)
    np.testing.assert_allclose(cov[0, 7, 7], 4 - 16 / 6)
    mean, _ = kf.predict(mean, cov)
    np.testing.assert_allclose(mean[0, 0], 9)


def test_kalman_yaw_flip():
    np.testing.assert_allclose(aligned_yaw(np.array([np.pi - 0.1]), np.array([0.0])), [-0.1])
    np.testing.assert_allclose(aligned_yaw(np.array([-3.0]), np.array([3.0])), [2 * np.pi - 3])
    kf = unit_filter()
    mean, cov = kf.initiate(CAR[None])
    flipped = CAR + np.array([0, 0, 0, 0, 0, 0, np.pi - 0.2])  # front and back confused, 0.2 off
    mean, _ = kf.update(mean, cov, flipped[None])
    np.testing.assert_allclose(mean[0, 3], -0.1)  # K = 1/2 of -0.2, not of pi - 0.2
