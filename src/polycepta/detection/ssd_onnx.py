"""A TensorFlow Object Detection API SSD exported to ONNX (the shipped person detector).

Such a graph takes a uint8 RGB image ``(1, H, W, 3)`` of any size (it resizes to its own
input, 300 x 300 for SSDLite-MobileNetV2) and ends with its own non-maximum suppression:
``detection_boxes (1, K, 4)`` as y1, x1, y2, x2 in [0, 1] of the image,
``detection_scores (1, K)``, ``detection_classes (1, K)`` as COCO label ids (1 = person) and
``num_detections (1,)``. Frames are resized to the network's size here (a 1080p frame costs
the graph's own resize more than OpenCV's), which keeps the boxes' [0, 1] coordinates.

A 300 x 300 input sees a wide frame squeezed: a 1080p frame is shrunk 6.4 times across. So
the frame is cut into overlapping vertical strips, each detected on its own, and the boxes are
merged by NMS: ``strips`` "auto" takes as many as make each strip at most STRIP_ASPECT times
as wide as it is tall (3 for 16:9, 2 for 4:3). On the MOT16 30-frame cuts, 1 / 2 / 3 strips
tracked at HOTA 16.7 / 24.9 / 27.7 (docs/results.md), at about 1 / 1.5 / 2.3 times the time.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from polycepta.structures import PolyceptaError

OUTPUTS = ("num_detections", "detection_boxes", "detection_scores", "detection_classes")
PERSON_LABEL = 1  # COCO label id of a person in the TF Object Detection API label map
INPUT_SIZE = (300, 300)  # SSDLite-MobileNetV2 COCO's (h, w)
STRIP_OVERLAP = 0.2  # of a strip's width, shared with the next one
STRIP_ASPECT = 0.75  # "auto" strips: at most this wide for their height
STRIP_NMS_IOU = 0.5  # a person found in two strips, or cut by a strip's edge, counts once
# The default cut, chosen on the MOT16 30-frame cuts with auto strips: 0.1 / 0.25 / 0.4 gave
# HOTA 29.1 / 28.2 / 27.2 (docs/results.md).
SSD_MIN_SCORE = 0.1


def auto_strips(width: int, height: int) -> int:
    """The fewest overlapping strips of a width x height frame each at most STRIP_ASPECT times
    as wide as tall (1 for a frame that narrow already)."""
    k = 1
    while strip_width(width, k) > STRIP_ASPECT * height:
        k += 1
    return k


def strip_width(width: int, strips: int) -> int:
    """Width of each of ``strips`` strips covering ``width`` with STRIP_OVERLAP between."""
    return int(np.ceil(width / (strips - (strips - 1) * STRIP_OVERLAP)))


def is_ssd_session(session) -> bool:
    """The session's outputs are the TF Object Detection API's four detection tensors."""
    names = {o.name.split(":")[0] for o in session.get_outputs()}
    return set(OUTPUTS) <= names


class SsdOnnxDetector:
    """``detector(image (H, W, 3) uint8 RGB) -> (n, 6)`` x1, y1, x2, y2, score, class rows in
    frame pixels, persons only (class 0, as a YOLO detector's), best first."""

    def __init__(self, path: str | Path, session, min_score: float = SSD_MIN_SCORE,
                 input_size: tuple[int, int] = INPUT_SIZE, strips: int | str = "auto"):  # fmt: skip
        self.path, self.session, self.min_score = Path(path), session, min_score
        self.input_size, self.strips = input_size, strips
        inputs = session.get_inputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 4 or inputs[0].type != "tensor(uint8)":
            raise PolyceptaError(f"{path}: an SSD detector takes one uint8 (1, H, W, 3) input")
        self.input_name = inputs[0].name
        by_name = {o.name.split(":")[0]: o.name for o in session.get_outputs()}
        self.output_names = [by_name[name] for name in OUTPUTS]

    def __call__(self, image: np.ndarray) -> np.ndarray:
        from polycepta.detection.yolo_onnx import nms

        height, width = image.shape[:2]
        strips = auto_strips(width, height) if self.strips == "auto" else int(self.strips)
        if strips == 1:
            return self._detect(image)
        size = strip_width(width, strips)
        parts = []
        for x0 in np.linspace(0, width - size, strips).round().astype(int):
            rows = self._detect(np.ascontiguousarray(image[:, x0 : x0 + size]))
            rows[:, [0, 2]] += x0
            parts.append(rows)
        rows = np.concatenate(parts)
        return rows[nms(rows[:, :4], rows[:, 4], rows[:, 5].astype(np.int64), STRIP_NMS_IOU)]

    def _detect(self, image: np.ndarray) -> np.ndarray:
        """Persons of one whole image, (n, 6) rows, best first."""
        height, width = image.shape[:2]
        resized = cv2.resize(image, self.input_size[::-1], interpolation=cv2.INTER_LINEAR)
        count, boxes, scores, labels = self.session.run(
            self.output_names, {self.input_name: resized[None]}
        )
        n = int(count[0])
        boxes, scores, labels = boxes[0, :n], scores[0, :n], labels[0, :n]
        keep = (labels == PERSON_LABEL) & (scores >= self.min_score)
        y1, x1, y2, x2 = (boxes[keep].astype(np.float64) * [height, width, height, width]).T
        rows = np.stack([x1, y1, x2, y2, scores[keep], np.zeros(int(keep.sum()))], axis=1)
        rows[:, :4] = np.clip(rows[:, :4], 0, [width, height, width, height])
        return rows[np.argsort(-rows[:, 4], kind="stable")]
