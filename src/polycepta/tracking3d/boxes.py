"""3D boxes in KITTI camera coordinates: corners, world transforms, projection to the image.

A box is a row ``x, y, z, l, w, h, yaw`` of an ``(n, 7)`` array: ``x, y, z`` the bottom centre
(camera coordinates: x right, y down, z forward), ``l`` along the object's heading, ``w``
across it, ``h`` upwards (towards -y), ``yaw`` the rotation about the y axis (KITTI ``ry``),
so that the heading is ``(cos yaw, 0, -sin yaw)``.

World coordinates are those of the ego poses (camera-to-world, the first camera is the
world), so "world" is again a y-down frame and the same box layout applies there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from polycepta.io.kitti3d import wrap_angle

BOX_DIM = 7
X, Y, Z, L, W, H, YAW = range(BOX_DIM)
# Objects this close to the camera plane (metres) or behind it cannot be projected: box
# edges are clipped at this depth first (the near plane).
NEAR_DEPTH = 0.1

# Unit corners (before scaling by l, h, w): bottom face 0-3, top face 4-7, counter-clockwise
# seen from above, so that the BEV polygons of all boxes share one orientation.
_CORNER_SIGNS = np.array(
    [
        [0.5, 0.0, 0.5],
        [0.5, 0.0, -0.5],
        [-0.5, 0.0, -0.5],
        [-0.5, 0.0, 0.5],
        [0.5, -1.0, 0.5],
        [0.5, -1.0, -0.5],
        [-0.5, -1.0, -0.5],
        [-0.5, -1.0, 0.5],
    ]
)
# The 12 edges of a box as corner index pairs (bottom, top, verticals).
_EDGES = np.array(
    [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]]
)


def _rotation_y(yaw: np.ndarray) -> np.ndarray:
    """(n,) -> (n, 3, 3) rotations about y (KITTI's R(ry))."""
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.zeros((len(yaw), 3, 3))
    rot[:, 0, 0], rot[:, 0, 2] = c, s
    rot[:, 1, 1] = 1.0
    rot[:, 2, 0], rot[:, 2, 2] = -s, c
    return rot


def corners(boxes: np.ndarray) -> np.ndarray:
    """(n, 7) boxes -> (n, 8, 3) corners (see :data:`_CORNER_SIGNS` for the order)."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, BOX_DIM)
    local = _CORNER_SIGNS[None] * boxes[:, None, [L, H, W]]  # l along x, h along -y, w along z
    return np.einsum("nij,nkj->nki", _rotation_y(boxes[:, YAW]), local) + boxes[:, None, :3]


def bev_corners(boxes: np.ndarray) -> np.ndarray:
    """(n, 7) boxes -> (n, 4, 2) ground-plane (x, z) corners of the bottom face."""
    return corners(boxes)[:, :4, :][:, :, [0, 2]]


def transform_boxes(boxes: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Apply a rigid transform (4, 4) to (n, 7) boxes -> (n, 7).

    The bottom centre is transformed as a point; the heading as a direction, projected back
    onto the ground plane (the poses' roll and pitch are small, and boxes stay upright).
    Sizes are unchanged; yaw is wrapped into [-pi, pi).
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, BOX_DIM)
    rot, shift = pose[:3, :3], pose[:3, 3]
    out = boxes.copy()
    out[:, :3] = boxes[:, :3] @ rot.T + shift
    heading = np.stack(
        [np.cos(boxes[:, YAW]), np.zeros(len(boxes)), -np.sin(boxes[:, YAW])], axis=1
    )
    heading = heading @ rot.T
    out[:, YAW] = wrap_angle(np.arctan2(-heading[:, 2], heading[:, 0]))
    return out


def invert_pose(pose: np.ndarray) -> np.ndarray:
    """(4, 4) rigid transform -> its inverse."""
    inverse = np.eye(4)
    inverse[:3, :3] = pose[:3, :3].T
    inverse[:3, 3] = -pose[:3, :3].T @ pose[:3, 3]
    return inverse


def observation_angle(boxes: np.ndarray) -> np.ndarray:
    """KITTI's alpha of (n, 7) camera boxes: ``ry - atan2(x, z)``, wrapped."""
    return wrap_angle(boxes[:, YAW] - np.arctan2(boxes[:, X], boxes[:, Z]))


def _near_clipped_points(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corners in front of the near plane plus edge crossings of it.

    Returns points (n, 20, 3) and valid (n, 20) bool: 8 corners, then one point per edge.
    """
    pts = corners(boxes)
    a, b = pts[:, _EDGES[:, 0]], pts[:, _EDGES[:, 1]]  # (n, 12, 3)
    za, zb = a[..., 2], b[..., 2]
    crosses = (za - NEAR_DEPTH) * (zb - NEAR_DEPTH) < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crosses, (NEAR_DEPTH - za) / (zb - za), 0.0)
    cut = a + t[..., None] * (b - a)
    points = np.concatenate([pts, cut], axis=1)
    valid = np.concatenate([pts[..., 2] >= NEAR_DEPTH, crosses], axis=1)
    return points, valid


def project_to_image(
    boxes: np.ndarray, P2: np.ndarray, image_size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """2D boxes of (n, 7) camera boxes in image 2, as KITTI's 2D boxes are made.

    The 3D box (clipped at the near plane) is projected with P2 (the points are rectified
    camera coordinates already); its corners' bounding box is clipped to the image
    ``[0, width - 1] x [0, height - 1]`` (KITTI's label convention).

    Returns:
        (n, 4) x1, y1, x2, y2 and (n,) bool valid: some part in front of the camera and a
        non-empty box inside the image. Invalid rows hold zeros.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, BOX_DIM)
    n = len(boxes)
    if n == 0:
        return np.zeros((0, 4)), np.zeros(0, bool)
    points, valid = _near_clipped_points(boxes)
    homo = points @ P2[:, :3].T + P2[:, 3]
    depth = np.where(valid, homo[..., 2], 1.0)
    uv = homo[..., :2] / depth[..., None]
    lo = np.where(valid[..., None], uv, np.inf).min(axis=1)
    hi = np.where(valid[..., None], uv, -np.inf).max(axis=1)
    width, height = image_size
    limit = np.array([width - 1.0, height - 1.0])
    box2d = np.concatenate([np.clip(lo, 0, limit), np.clip(hi, 0, limit)], axis=1)
    ok = valid.any(axis=1) & (box2d[:, 2] > box2d[:, 0]) & (box2d[:, 3] > box2d[:, 1])
    return np.where(ok[:, None], box2d, 0.0), ok


@dataclass(frozen=True)
class FrameView:
    """Where the tracker's coordinates sit in one frame, and how to see them in the image.

    Attributes:
        pose: (4, 4) tracking-frame-from-camera transform: the ego pose (camera-to-world)
            with ego-motion compensation, identity without it (tracks live in the camera).
        P2: (3, 4) camera projection.
        image_size: (width, height) in pixels.
    """

    pose: np.ndarray
    P2: np.ndarray
    image_size: tuple[int, int]

    def to_tracking(self, camera_boxes: np.ndarray) -> np.ndarray:
        """(n, 7) camera boxes -> (n, 7) boxes in the tracking frame."""
        return transform_boxes(camera_boxes, self.pose)

    def to_camera(self, boxes: np.ndarray) -> np.ndarray:
        """(n, 7) tracking-frame boxes -> (n, 7) camera boxes of this frame."""
        return transform_boxes(boxes, invert_pose(self.pose))

    def to_image(self, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, 7) tracking-frame boxes -> (n, 4) clipped 2D boxes and (n,) valid."""
        return project_to_image(self.to_camera(boxes), self.P2, self.image_size)
