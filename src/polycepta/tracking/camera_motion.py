"""Camera-motion compensation (CMC): the global image motion between frames, applied to every
track's Kalman state before association, as BoT-SORT does (Aharon et al. 2022, Section 3.2).

A moving camera shifts every box by the same image motion, which a constant-velocity model in
image space cannot predict. The motion is estimated as a 2D similarity (rotation, scale,
translation) from sparse optical flow of corner features between the previous and the current
frame, on a reduced grey image (OpenCV's ``goodFeaturesToTrack``, ``calcOpticalFlowPyrLK`` and
``estimateAffinePartial2D`` with RANSAC), and mapped into the boxes' pixel coordinates.

Shapes: ``affine (2, 3)`` maps a point of the previous frame ``p`` to ``A[:, :2] @ p + A[:, 2]``
in the current one; Kalman ``mean (k, 8)`` and ``cov (k, 8, 8)`` as in
:mod:`polycepta.tracking.kalman` (``x, y, a, h, vx, vy, va, vh``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from polycepta.structures import PolyceptaError

IDENTITY = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class CameraMotionConfig:
    """Settings of the motion estimate.

    Attributes:
        width: frames are reduced to about this many pixels wide before features are found
            (BoT-SORT reduces by 2; a fixed width keeps the cost the same for any frame size).
        max_corners: at most this many corner features per frame.
        quality: ``goodFeaturesToTrack``'s quality level (relative to the best corner).
            On the synthetic pan (``panning_scenario``, detections masked out), 0.01
            (BoT-SORT's) with 600 corners at 480 px missed the shift by a median 0.9 px (up
            to 9 px) on its smooth background; 0.001 with 300 corners at 320 px by 0.13 px
            (at most 0.9), and the optical flow of 1,000 corners cost 3x as much.
        min_inliers: fewer RANSAC inliers than this and the frame counts as not moved.
        min_shift: a motion that moves no corner of the frame by more than this fraction of
            the frame's diagonal counts as none. A static camera's estimate wanders (corner
            shift at most 0.56 px on TUD-Campus, 0.32 on TUD-Stadtmitte, 2.25 on 1080p
            MOT16-09: 0.07-0.10 % of the diagonal; a moving cut such as MOT16-10 moves a
            median 10.8 px a frame), and on short sequences even that flips associations.
        window: the optical flow's window (pixels a side, ``calcOpticalFlowPyrLK``'s
            ``winSize``); its cost grows with the window's area, and it dominated the
            estimate at OpenCV's default 21.
        levels: pyramid levels above the reduced frame (``maxLevel``): the flow follows
            about ``window // 2 * (2 ** (levels + 1) - 1)`` reduced pixels a frame (28 at 9 and 2,
            170 px of a 1080p frame; MOT16-10 moves a median 10.8).
            9 and 2 against OpenCV's 21 and 3 (bench/camera_motion_cost.py,
            bench/camera_motion_tracks.py, docs/results.md 2026-12-24): the flow 0.4 ms
            instead of 1.7-4 ms per frame, the synthetic pan missed by a median 0.08 px (at
            most 1.0) instead of 0.14 (1.0), the moving cuts tracked within 0.1 HOTA, no
            static sequence moved (OpenCV's defaults moved one frame of MOT16-09).
        iterations: at most this many Lucas-Kanade steps per point and level.
        follow: the corners that agree with the frame's motion (RANSAC inliers) are followed
            into the next frame while at least this fraction of ``max_corners`` remain; fewer,
            and corners are found afresh outside the detections (None: afresh every frame).
            Finding them cost as much as the flow at 9 and 2; at 0.5 the estimate took
            half the time, the moving cuts tracked as well or better (motion only 38.0 ->
            38.3 HOTA), and no static sequence moved (at 0.3 MOT16-09 moved in 42 frames:
            too few corners left to tell a still camera).
    """

    width: int = 320
    max_corners: int = 300
    quality: float = 0.001
    min_inliers: int = 12
    min_shift: float = 0.0015
    window: int = 9
    levels: int = 2
    iterations: int = 30
    follow: float | None = 0.5

    def __post_init__(self) -> None:
        if self.width < 32 or self.max_corners < 4 or self.min_inliers < 3:
            raise PolyceptaError(
                "camera motion: need width >= 32, max_corners >= 4 and min_inliers >= 3"
            )
        if not 0.0 <= self.min_shift < 1.0:
            raise PolyceptaError(f"camera motion min_shift must be in [0, 1), got {self.min_shift}")
        if not 0.0 < self.quality < 1.0:
            raise PolyceptaError(f"camera motion quality must be in (0, 1), got {self.quality}")
        if self.follow is not None and not 0.0 < self.follow <= 1.0:
            raise PolyceptaError(f"camera motion follow: in (0, 1] or None, not {self.follow}")
        if self.window < 3 or self.levels < 0 or self.iterations < 1:
            raise PolyceptaError("camera motion: need window >= 3, levels >= 0 and iterations >= 1")


class CameraMotion(Protocol):
    """What the tracker asks of a camera-motion estimate."""

    needs_image: bool

    def estimate(
        self, image: np.ndarray | None, frame_scale: float = 1.0, boxes: np.ndarray | None = None
    ) -> np.ndarray:
        """-> affine (2, 3) from the previous frame to this one, in box pixels; ``boxes``
        (n, 4): this frame's detections, whose pixels move with the objects, not the camera."""

    def reset(self) -> None: ...


class SparseFlowMotion:
    """The camera's motion from frame to frame, from sparse optical flow (one per sequence)."""

    needs_image = True

    def __init__(self, config: CameraMotionConfig | None = None):
        self.config = config or CameraMotionConfig()
        self.reset()

    def reset(self) -> None:
        self._previous = None  # reduced grey image of the previous frame
        self._points = None  # its corner features (p, 1, 2) float32

    def estimate(
        self, image: np.ndarray | None, frame_scale: float = 1.0, boxes: np.ndarray | None = None
    ) -> np.ndarray:
        """image (H, W, 3) uint8 RGB (the frame at ``frame_scale`` of the boxes' size) ->
        affine (2, 3) from the previous frame to this one, in box pixels; identity for the
        first frame, a missing image, or too few consistent features. Corners are found
        outside ``boxes`` (n, 4, box pixels), on the background, and followed from frame to
        frame while enough of them agree (``CameraMotionConfig.follow``)."""
        import cv2

        if image is None:
            self.reset()
            return IDENTITY.copy()
        grey = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
        reduce = max(1.0, grey.shape[1] / self.config.width)
        if reduce > 1.0:
            size = (round(grey.shape[1] / reduce), round(grey.shape[0] / reduce))
            grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
        affine, followed = IDENTITY.copy(), None
        if self._previous is not None and self._points is not None and len(self._points) >= 4:
            found, followed = self._affine(self._previous, grey, self._points)
            if found is not None:
                affine = found
                # Reduced pixels -> box pixels: the linear part is unchanged, the shift grows.
                affine[:, 2] *= reduce / frame_scale
                size = np.array(image.shape[1::-1]) / frame_scale
                if largest_shift(affine, size) <= self.config.min_shift * np.hypot(*size):
                    affine = IDENTITY.copy()
        self._previous = grey
        if self._enough(followed):
            self._points = followed  # the background's corners, followed into this frame
            return affine
        self._points = cv2.goodFeaturesToTrack(
            grey,
            self.config.max_corners,
            self.config.quality,
            3.0,
            mask=background_mask(grey.shape, boxes, frame_scale / reduce),
            blockSize=3,
        )
        return affine

    def _enough(self, followed: np.ndarray | None) -> bool:
        """Whether the corners followed into this frame (q, 1, 2) serve the next one."""
        keep = self.config.follow
        return (
            keep is not None
            and followed is not None
            and len(followed) >= keep * self.config.max_corners
        )

    def _affine(self, previous, grey, points) -> tuple[np.ndarray | None, np.ndarray | None]:
        """-> (affine (2, 3) in reduced pixels or None, the RANSAC inliers' positions in
        ``grey`` (q, 1, 2) float32 or None)."""
        import cv2

        cfg = self.config
        moved, status, _ = cv2.calcOpticalFlowPyrLK(
            previous,
            grey,
            points,
            None,
            winSize=(cfg.window, cfg.window),
            maxLevel=cfg.levels,
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, cfg.iterations, 0.01),
        )
        ok = status.reshape(-1) == 1
        if ok.sum() < self.config.min_inliers:
            return None, None
        affine, inliers = cv2.estimateAffinePartial2D(
            points[ok], moved[ok], method=cv2.RANSAC, ransacReprojThreshold=1.0
        )
        if affine is None or inliers is None or inliers.sum() < self.config.min_inliers:
            return None, None
        return affine.astype(np.float64), moved[ok][inliers.reshape(-1) == 1]


def largest_shift(affine: np.ndarray, size: np.ndarray) -> float:
    """How far (pixels) ``affine`` moves the farthest corner of a frame of ``size`` (W, H)."""
    w, h = size
    corners = np.array([[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]])
    moved = corners @ affine[:, :2].T + affine[:, 2]
    return float(np.linalg.norm(moved - corners, axis=1).max())


def background_mask(shape, boxes: np.ndarray | None, scale: float) -> np.ndarray | None:
    """(H, W) uint8, 255 outside every box (n, 4, scaled by ``scale`` to the image), 0 inside;
    None without boxes."""
    if boxes is None or len(boxes) == 0:
        return None
    mask = np.full(shape[:2], 255, np.uint8)
    scaled = np.round(np.asarray(boxes, dtype=np.float64) * scale).astype(np.int64)
    scaled = np.clip(scaled, 0, [shape[1], shape[0], shape[1], shape[0]])
    for x1, y1, x2, y2 in scaled:
        mask[y1:y2, x1:x2] = 0
    return mask


class PrecomputedMotion:
    """Affines measured beforehand, one per frame in order (sweeps that replay a sequence
    without decoding it): ``affines (T, 2, 3)``; frames past the end are not moved."""

    needs_image = False

    def __init__(self, affines: np.ndarray):
        self.affines = np.asarray(affines, dtype=np.float64).reshape(-1, 2, 3)
        self.reset()

    def reset(self) -> None:
        self._frame = 0

    def estimate(self, image=None, frame_scale: float = 1.0, boxes=None) -> np.ndarray:
        self._frame += 1
        if self._frame > len(self.affines):
            return IDENTITY.copy()
        return self.affines[self._frame - 1].copy()


def warp_states(
    mean: np.ndarray, cov: np.ndarray, affine: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Every track's Kalman state moved with the camera: mean (k, 8), cov (k, 8, 8) -> same.

    Centre: ``R @ p + t``; centre velocity: ``R @ v``; height and its velocity: times the
    similarity's scale ``sqrt(|det R|)``; the aspect ratio is unchanged by a similarity.
    The covariance is carried through the same linear map ``T P T^T``.
    """
    if len(mean) == 0 or np.array_equal(affine, IDENTITY):
        return mean, cov  # a still camera (most frames of a static one): nothing to move
    rot = affine[:, :2]
    scale = float(np.sqrt(abs(np.linalg.det(rot))))
    linear = np.eye(8)
    linear[0:2, 0:2] = rot
    linear[4:6, 4:6] = rot
    linear[3, 3] = linear[7, 7] = scale
    mean = mean @ linear.T
    mean[:, 0:2] += affine[:, 2]
    cov = linear @ cov @ linear.T
    return mean, cov
