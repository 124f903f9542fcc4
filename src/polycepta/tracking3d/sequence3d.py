"""Running the 3D tracker over a KITTI tracking sequence and writing KITTI result files.

A sequence is read from a KITTI-tracking root (``calib/SSSS.txt``, ``pose/SSSS.txt``), a 3D
detection folder (``SSSS.txt``), optionally a 2D detection folder (``SSSS.txt``, the second
setting) and optionally an image root (``image_02/SSSS/NNNNNN.png``, the first setting's crops
of projected boxes). Its length is the number of ego poses; frames are KITTI's 0-based ones.

Preparing the frames (world transform, projections, 2D-3D matching) is done before tracking,
so that :func:`track_frames` times the tracker alone.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from polycepta.boxes import iou_matrix
from polycepta.io.kitti3d import (
    Calibration,
    Detections3D,
    kitti_image_size,
    read_calibration,
    read_detections_2d,
    read_detections_3d,
    read_poses,
)
from polycepta.tracking.assignment import linear_assignment
from polycepta.tracking3d.boxes import FrameView, observation_angle, project_to_image
from polycepta.tracking3d.config3d import Tracker3DConfig
from polycepta.tracking3d.frame3d import Frame3D
from polycepta.tracking3d.ghosts import remove_ghosts
from polycepta.tracking3d.tracker3d import Tracker3D

RESULT_TYPE = "Car"


@dataclass
class Sequence3D:
    """Inputs of one sequence.

    Attributes:
        name: ``SSSS``. det: the 3D detections. calib: its calibration. poses: (T, 4, 4)
        camera-to-world, T = length. image_size: (width, height). det2d: (frame (k,), boxes
        (k, 4), score (k,)) or None. image_dir: ``.../image_02/SSSS`` or None.
    """

    name: str
    det: Detections3D
    calib: Calibration
    poses: np.ndarray
    image_size: tuple[int, int]
    det2d: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    image_dir: Path | None = None

    @property
    def length(self) -> int:
        return len(self.poses)

    def image_path(self, frame: int) -> Path:
        assert self.image_dir is not None
        return self.image_dir / f"{frame:06d}.png"


def load_sequence3d(
    root: str | Path,
    det3d: str | Path,
    name: str,
    det2d: str | Path | None = None,
    images: str | Path | None = None,
) -> Sequence3D:
    """Read sequence ``name`` (``SSSS``); see the module doc for the folders."""
    root = Path(root)
    poses = read_poses(root / "pose" / f"{name}.txt")
    det_path = Path(det3d) / f"{name}.txt"
    det = read_detections_3d(det_path, length=len(poses))
    seq = Sequence3D(
        name, det, read_calibration(root / "calib" / f"{name}.txt"), poses, kitti_image_size(name)
    )
    if det2d is not None:
        path2d = Path(det2d) / f"{name}.txt"
        seq.det2d = read_detections_2d(path2d, length=len(poses))
    if images is not None:
        from polycepta.io.frames import read_image

        seq.image_dir = Path(images) / "image_02" / name
        first = read_image(seq.image_path(0))  # the real size beats the table
        seq.image_size = (first.shape[1], first.shape[0])
    return seq


def _fuse_2d(box2d, valid, det2d_boxes, config: Tracker3DConfig):
    """Second setting: one-to-one 2D IoU matching of projected 3D detections (n, 4) and 2D
    detections (k, 4) -> confirmed (n,) bool, the confirming 2D box of each (n, 4; NaN rows
    where none) and the unmatched 2D boxes (j, 4)."""
    cost = 1.0 - iou_matrix(box2d, det2d_boxes)
    cost[~valid] = np.inf
    matches, _, free = linear_assignment(cost, 1.0 - config.fusion2d.match_iou)
    confirmed = np.zeros(len(box2d), bool)
    confirmed[matches[:, 0]] = True
    confirm_box = np.full((len(box2d), 4), np.nan)
    confirm_box[matches[:, 0]] = det2d_boxes[matches[:, 1]]
    return confirmed, confirm_box, det2d_boxes[free]


def prepare_frames(seq: Sequence3D, config: Tracker3DConfig, load_images: bool = False):
    """Frame3D inputs of every frame (tracking-frame boxes, projections, 2D fusion) and the
    FrameView of each. With ``load_images`` a frame with detections carries its image's path
    (``Frame3D.image_path``); :func:`track_frames` decodes it when the frame is tracked, so a
    sequence's images are never all held at once (about 1.4 MB each at 1242 x 375)."""
    frames, views = [], []
    for f in range(seq.length):
        pose = seq.poses[f] if config.ego_motion else np.eye(4)
        view = FrameView(pose, seq.calib.P2, seq.image_size)
        rows = seq.det.rows_at(f)
        cam = seq.det.boxes[rows]
        box2d, valid = project_to_image(cam, seq.calib.P2, seq.image_size)
        frame = Frame3D(view.to_tracking(cam), seq.det.score[rows], view, box2d, valid)
        if seq.det2d is not None:
            lo, hi = np.searchsorted(seq.det2d[0], [f, f + 1])
            keep = seq.det2d[2][lo:hi] >= config.fusion2d.min_score_2d
            frame.confirmed, frame.confirm_box, frame.free_2d = _fuse_2d(
                box2d, valid, seq.det2d[1][lo:hi][keep], config
            )
        if load_images and seq.image_dir is not None and len(rows):
            frame.image_path = seq.image_path(f)
        frames.append(frame)
        views.append(view)
    return frames, views


def track_frames(tracker: Tracker3D, frames: list[Frame3D]):
    """Run a freshly reset tracker over prepared frames, then remove its ghost tracks
    (:mod:`.ghosts`) -> (outputs per frame, seconds spent in ``tracker.update`` and the
    removal; decoding a frame's image is not counted)."""
    from polycepta.io.frames import read_image

    tracker.reset()
    outputs, seconds = [], 0.0
    for frame in frames:
        if frame.image_path is not None:
            frame = dataclasses.replace(frame, image=read_image(frame.image_path))
        start = time.perf_counter()
        outputs.append(tracker.update(frame))
        seconds += time.perf_counter() - start
    start = time.perf_counter()
    outputs = remove_ghosts(outputs, tracker.config)
    return outputs, seconds + time.perf_counter() - start


def result_lines(seq: Sequence3D, outputs, views: list[FrameView]) -> list[str]:
    """KITTI tracking result lines ``frame id type truncated occluded alpha x1 y1 x2 y2 h w l
    x y z ry score`` (camera coordinates of each frame; truncation and occlusion unknown, -1).

    The 2D box is the projected 3D box clipped to the image, or the 2D detection that kept
    the track; tracks whose box does not reach the image are not reported."""
    lines = []
    for f, (out, view) in enumerate(zip(outputs, views, strict=True)):
        if not len(out.track_id):
            continue
        cam = view.to_camera(out.boxes)
        box2d, valid = project_to_image(cam, seq.calib.P2, seq.image_size)
        from_2d = ~np.isnan(out.box2d[:, 0])
        box2d[from_2d], valid = out.box2d[from_2d], valid | from_2d
        alpha = observation_angle(cam)
        for i in np.flatnonzero(valid):
            x, y, z, length, width, height, yaw = cam[i]
            x1, y1, x2, y2 = box2d[i]
            lines.append(
                f"{f} {out.track_id[i]} {RESULT_TYPE} -1 -1 {alpha[i]:.4f} {x1:.2f} {y1:.2f} "
                f"{x2:.2f} {y2:.2f} {height:.4f} {width:.4f} {length:.4f} {x:.4f} {y:.4f} "
                f"{z:.4f} {yaw:.4f} {out.score[i]:.4f}"
            )
    return lines


def run_sequence(seq: Sequence3D, tracker: Tracker3D) -> tuple[list[str], float, int]:
    """Track one sequence -> (result lines, tracker seconds, frames)."""
    needs = seq.image_dir is not None and tracker.appearance.needs_image
    frames, views = prepare_frames(seq, tracker.config, load_images=needs)
    outputs, seconds = track_frames(tracker, frames)
    return result_lines(seq, outputs, views), seconds, len(frames)


def write_lines(path: Path, lines: list[str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(line + "\n" for line in lines))
