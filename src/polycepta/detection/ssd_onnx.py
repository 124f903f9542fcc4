"""A TensorFlow Object Detection API SSD exported to ONNX (the shipped person detector).

Such a graph takes a uint8 RGB image ``(1, H, W, 3)`` of any size (it resizes to its own
input, 300 x 300 for SSDLite-MobileNetV2) and ends with its own non-maximum suppression:
``detection_boxes (1, K, 4)`` as y1, x1, y2, x2 in [0, 1] of the image,
``detection_scores (1, K)``, ``detection_classes (1, K)`` as COCO label ids (1 = person) and
``num_detections (1,)``. Frames are resized to the network's size here (a 1080p frame costs
the graph's own resize more than OpenCV's), which keeps the boxes' [0, 1] coordinates.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from polycepta.structures import PolyceptaError

OUTPUTS = ("num_detections", "detection_boxes", "detection_scores", "detection_classes")
PERSON_LABEL = 1  # COCO label id of a person in the TF Object Detection API label map
INPUT_SIZE = (300, 300)  # SSDLite-MobileNetV2 COCO's (h, w)


def is_ssd_session(session) -> bool:
    """The session's outputs are the TF Object Detection API's four detection tensors."""
    names = {o.name.split(":")[0] for o in session.get_outputs()}
    return set(OUTPUTS) <= names


class SsdOnnxDetector:
    """``detector(image (H, W, 3) uint8 RGB) -> (n, 6)`` x1, y1, x2, y2, score, class rows in
    frame pixels, persons only (class 0, as a YOLO detector's), best first."""

    def __init__(self, path: str | Path, session, min_score: float = 0.25,
                 input_size: tuple[int, int] = INPUT_SIZE):  # fmt: skip
        self.path, self.session, self.min_score = Path(path), session, min_score
        self.input_size = input_size
        inputs = session.get_inputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 4 or inputs[0].type != "tensor(uint8)":
            raise PolyceptaError(f"{path}: an SSD detector takes one uint8 (1, H, W, 3) input")
        self.input_name = inputs[0].name
        by_name = {o.name.split(":")[0]: o.name for o in session.get_outputs()}
        self.output_names = [by_name[name] for name in OUTPUTS]

    def __call__(self, image: np.ndarray) -> np.ndarray:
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
