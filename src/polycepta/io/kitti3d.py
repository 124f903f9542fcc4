"""KITTI tracking 3D inputs: LiDAR 3D detections, calibration, ego poses, 2D detections.

Formats (one object or frame per line; errors name ``file:line`` like the other readers):
    * 3D detections (RobMOT's files, KITTI layout without the track id, space separated)::

          frame type -1 -1 alpha x1 y1 x2 y2 h w l x y z ry score

      ``x y z`` is the bottom centre of the box in rectified camera coordinates (x right,
      y down, z forward), ``ry`` the rotation about the camera y axis.
    * calibration: ``KEY: v1 v2 ...`` lines; ``P2`` (3x4), ``R0_rect`` (3x3) and
      ``Tr_velo_to_cam`` (3x4) are read (the tracking devkit's ``R_rect`` / ``Tr_velo_cam``
      spellings are accepted too).
    * ego poses: one line of 12 numbers per frame, a 3x4 camera-to-world matrix (row major).
    * RRC 2D detections: ``frame,x1,y1,x2,y2,score``.

Frames stay 0-based here, as in the KITTI files and the result files TrackEval reads.
Boxes are ``(n, 7)`` arrays ``x, y, z, l, w, h, yaw`` (see :mod:`polycepta.tracking3d.boxes`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from polycepta.io.rows import check_integer, first_bad_row, parse_rows, read_text
from polycepta.structures import InputError

DET3D_COLUMNS = 17
DET2D_COLUMNS = 6
POSE_COLUMNS = 12
_TYPE_COLUMN = 1
_CALIB_SHAPES = {"P2": (3, 4), "R0_rect": (3, 3), "Tr_velo_to_cam": (3, 4)}
_CALIB_ALIASES = {"R_rect": "R0_rect", "Tr_velo_cam": "Tr_velo_to_cam"}

# KITTI tracking image sizes (width, height) of the training sequences, as published with the
# dataset; the label boxes confirm them (their largest x2, y2 are width - 1, height - 1).
# The calibration files carry no image size, and no images exist here.
KITTI_IMAGE_SIZE = (1242, 375)
KITTI_TRACKING_IMAGE_SIZES = {
    **{f"{s:04d}": (1242, 375) for s in range(14)},
    **{f"{s:04d}": (1224, 370) for s in range(14, 18)},
    "0018": (1238, 374),
    "0019": (1238, 374),
    "0020": (1241, 376),
}


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles (any shape) wrapped into [-pi, pi) (VirConv / PV-RCNN rows carry -2 pi)."""
    return (np.asarray(angle, dtype=np.float64) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class Detections3D:
    """The 3D detections of one sequence, n rows.

    Attributes:
        frame: (n,) int64, 0-based KITTI frame.
        boxes: (n, 7) float64 ``x, y, z, l, w, h, yaw`` in camera coordinates, yaw wrapped.
        score: (n,) float64, the detector's raw score (a logit for these detectors).
        alpha: (n,) float64 observation angle, wrapped.
        box2d: (n, 4) float64 ``x1, y1, x2, y2`` as written in the file.
        type: (n,) str, the object type.
    """

    frame: np.ndarray
    boxes: np.ndarray
    score: np.ndarray
    alpha: np.ndarray
    box2d: np.ndarray
    type: np.ndarray

    def rows_at(self, frame: int) -> np.ndarray:
        """Row indices of one 0-based frame (frames are sorted on reading)."""
        lo, hi = np.searchsorted(self.frame, [frame, frame + 1])
        return np.arange(lo, hi)


@dataclass(frozen=True)
class Calibration:
    """P2 (3, 4) projection of rectified camera points into image 2; R0_rect (3, 3);
    Tr_velo_to_cam (3, 4) LiDAR to (unrectified) camera 0."""

    P2: np.ndarray
    R0_rect: np.ndarray
    Tr_velo_to_cam: np.ndarray


def _check_frames(path: Path, rows, frame: np.ndarray, length: int | None) -> None:
    """Frames must be >= 0 and, with ``length`` (the sequence's ego poses), below it."""
    first_bad_row(path, rows.lines, frame < 0, lambda i: f"frame must be >= 0, got {frame[i]}")
    if length is not None:
        first_bad_row(
            path,
            rows.lines,
            frame >= length,
            lambda i: f"frame {frame[i]} is beyond the {length} ego poses (frames 0..{length - 1})",
        )


def read_detections_3d(
    path: str | Path, types: tuple[str, ...] | None = ("Car",), length: int | None = None
) -> Detections3D:
    """Read a 3D detection file (17 fields, see module doc), sorted by frame (stable).

    types: object types to keep (None keeps all). length: the sequence's frame count (its ego
    poses), None: unchecked. Sizes must be positive; a negative size, a frame outside the
    sequence or any non-number is an InputError at its line.
    """
    path = Path(path)
    rows = parse_rows(
        path, read_text(path), (DET3D_COLUMNS,), delimiter=None, text_columns=(_TYPE_COLUMN,)
    )
    if len(rows) == 0:
        return Detections3D(
            np.zeros(0, np.int64),
            np.zeros((0, 7)),
            *(np.zeros(0),) * 2,
            np.zeros((0, 4)),
            np.zeros(0, str),
        )
    frame = check_integer(path, rows, 0, "frame")
    _check_frames(path, rows, frame, length)
    v = rows.values
    hwl = v[:, 9:12]
    first_bad_row(
        path,
        rows.lines,
        (hwl <= 0).any(axis=1),
        lambda i: f"box size h w l must be > 0, got {hwl[i].tolist()}",
    )
    first_bad_row(
        path,
        rows.lines,
        (v[:, 7] < v[:, 5]) | (v[:, 8] < v[:, 6]),
        lambda i: f"2D box needs x2 >= x1 and y2 >= y1, got {v[i, 5:9].tolist()}",
    )
    boxes = np.column_stack([v[:, 12:15], hwl[:, 2], hwl[:, 1], hwl[:, 0], wrap_angle(v[:, 15])])
    names = rows.text[_TYPE_COLUMN]
    keep = np.ones(len(rows), bool) if types is None else np.isin(names, types)
    order = np.flatnonzero(keep)[np.argsort(frame[keep], kind="stable")]
    return Detections3D(
        frame[order],
        boxes[order],
        v[order, 16],
        wrap_angle(v[order, 4]),
        v[order, 5:9],
        names[order],
    )


def read_calibration(path: str | Path) -> Calibration:
    """Read a KITTI calibration file (``KEY: numbers`` lines; see module doc)."""
    path = Path(path)
    found: dict[str, np.ndarray] = {}
    for number, line in enumerate(read_text(path).split("\n"), start=1):
        if not line.strip():
            continue
        key, sep, rest = line.partition(":")
        if not sep:
            raise InputError(path, f"expected 'KEY: numbers', got {line.strip()[:30]!r}", number)
        key = _CALIB_ALIASES.get(key.strip(), key.strip())
        if key not in _CALIB_SHAPES:
            continue  # P0, P1, P3, Tr_imu_to_velo: not needed here
        fields = rest.split()
        shape = _CALIB_SHAPES[key]
        if len(fields) != shape[0] * shape[1]:
            raise InputError(
                path, f"{key} needs {shape[0] * shape[1]} numbers, got {len(fields)}", number
            )
        # Padded with empty lines so that a bad number is reported at its own line (its
        # column counts the numbers after the key).
        text = "\n" * (number - 1) + " ".join(fields)
        values = parse_rows(path, text, (len(fields),), delimiter=None).values[0]
        found[key] = values.reshape(shape)
    missing = [k for k in _CALIB_SHAPES if k not in found]
    if missing:
        raise InputError(path, f"missing calibration keys {', '.join(missing)}")
    return Calibration(found["P2"], found["R0_rect"], found["Tr_velo_to_cam"])


def read_poses(path: str | Path) -> np.ndarray:
    """Ego poses -> (T, 4, 4) camera-to-world matrices, one per 0-based frame.

    The rotation part of every line must be a rotation (R R^T = I within 1e-3, det > 0).
    """
    path = Path(path)
    rows = parse_rows(path, read_text(path), (POSE_COLUMNS,), delimiter=None)
    if len(rows) == 0:
        raise InputError(path, "no poses in this file")
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :] = rows.values.reshape(-1, 3, 4)
    rot = poses[:, :3, :3]
    error = np.abs(rot @ rot.transpose(0, 2, 1) - np.eye(3)).max(axis=(1, 2))
    first_bad_row(
        path,
        rows.lines,
        (error > 1e-3) | (np.linalg.det(rot) <= 0),
        lambda i: f"the 3x3 part is not a rotation (|R R^T - I| = {error[i]:.3g})",
    )
    return poses


def read_detections_2d(
    path: str | Path, length: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RRC 2D detections -> frame (n,) int64 0-based, boxes (n, 4) x1y1x2y2, score (n,),
    sorted by frame (stable). Boxes need x2 > x1 and y2 > y1; with ``length``, frames below
    it."""
    path = Path(path)
    rows = parse_rows(path, read_text(path), (DET2D_COLUMNS,), delimiter=",")
    if len(rows) == 0:
        return np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros(0)
    frame = check_integer(path, rows, 0, "frame")
    _check_frames(path, rows, frame, length)
    box = rows.values[:, 1:5]
    first_bad_row(
        path,
        rows.lines,
        (box[:, 2] <= box[:, 0]) | (box[:, 3] <= box[:, 1]),
        lambda i: f"box needs x2 > x1 and y2 > y1, got {box[i].tolist()}",
    )
    order = np.argsort(frame, kind="stable")
    return frame[order], box[order], rows.values[order, 5]


def kitti_image_size(sequence: str) -> tuple[int, int]:
    """(width, height) of a KITTI tracking training sequence's images (see the table above);
    :data:`KITTI_IMAGE_SIZE` for a sequence not in it."""
    return KITTI_TRACKING_IMAGE_SIZES.get(sequence, KITTI_IMAGE_SIZE)


def read_seqmap(path: str | Path) -> dict[str, int]:
    """TrackEval KITTI seqmap (``SSSS empty 000000 NNNNNN`` lines) -> {sequence: frames}."""
    path = Path(path)
    out: dict[str, int] = {}
    for number, line in enumerate(read_text(path).split("\n"), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 4 or not fields[0].isdigit() or not fields[3].isdigit():
            raise InputError(path, "expected 'SSSS empty 000000 NNNNNN'", number)
        out[f"{int(fields[0]):04d}"] = int(fields[3])
    if not out:
        raise InputError(path, "no sequences in this seqmap")
    return out
