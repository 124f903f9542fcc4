"""The 3D tracker's frame boundary: one frame's detections in (:class:`Frame3D`), its reported
tracks out (:class:`Output3D`), as :meth:`polycepta.tracking3d.tracker3d.Tracker3D.update`
takes and returns them. Shapes: n detections, k reported tracks.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from polycepta.tracking3d.boxes import FrameView


@dataclass
class Frame3D:
    """One frame's input, n 3D detections in the tracker's coordinates.

    Attributes:
        boxes: (n, 7) ``x, y, z, l, w, h, yaw`` in the tracking frame (world or camera).
        scores: (n,) raw detector scores.
        view: how tracking-frame boxes project into this frame's image (needed for the 2D
            keep-alive); None without calibration.
        box2d: (n, 4) projected detection boxes for appearance crops, or None.
        box2d_valid: (n,) bool, the projection lies in the image.
        confirmed: (n,) bool, a 2D detection confirms the 3D one (second setting), or None.
        confirm_box: (n, 4) that 2D detection's box (NaN rows where none), or None.
        free_2d: (k, 4) 2D detections that confirm no 3D detection, or None.
        image: (H, W, 3) uint8 RGB, only when the appearance cue needs pixels.
        image_path: where that image is, for a frame prepared before it is decoded.
    """

    boxes: np.ndarray
    scores: np.ndarray
    view: FrameView | None = None
    box2d: np.ndarray | None = None
    box2d_valid: np.ndarray | None = None
    confirmed: np.ndarray | None = None
    confirm_box: np.ndarray | None = None
    free_2d: np.ndarray | None = None
    image: np.ndarray | None = None
    image_path: Path | None = None


@dataclass
class Output3D:
    """Reported tracks of one frame, k rows sorted by id.

    Attributes:
        track_id: (k,) int64. boxes: (k, 7) tracking-frame boxes. score: (k,) score of the
        last matched detection. det_index: (k,) row of the matched 3D detection, -1 when only
        a 2D detection kept the track or it coasts (predicted box). box2d: (k, 4) that 2D
        detection's box, or the 2D box that confirmed the matched 3D detection
        (``fusion2d.output_confirming_box``), NaN otherwise. confirmed: (k,) bool, a 2D
        detection confirmed the matched 3D one (False where none matched), or None when no
        2D detections were fused.
    """

    track_id: np.ndarray
    boxes: np.ndarray
    score: np.ndarray
    det_index: np.ndarray
    box2d: np.ndarray
    confirmed: np.ndarray | None = None
