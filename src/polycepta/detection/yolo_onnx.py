"""A YOLO-format ONNX detector run with onnxruntime, for `polycepta track VIDEO --detector`.

Exported YOLO models come in these output layouts, boxes as centre x, centre y, width, height
in the pixels of the (letterboxed) network input:

- YOLOv8 / v11 style ``(1, 4 + nc, N)``: the box, then one score per class;
- YOLOv5 / v7 style ``(1, N, 5 + nc)``: the box, an objectness, then class probabilities
  (score = objectness x class probability), N = 3 anchors per cell of the stride 8, 16 and
  32 grids;
- YOLOX ``(1, N, 5 + nc)`` as v5 but anchor-free, N = one candidate per grid cell. Its exporter
  leaves the grid decoding out by default (``yolox-raw``: x, y offsets in cells and log width,
  height, decoded here: ``x = (x + col) * stride``, ``w = exp(w) * stride``); with
  ``--decode_in_inference`` the boxes come decoded (``yolox``).

v5 / v8 frames are letterboxed as their exporters expect (resized keeping the aspect ratio,
centred, padded with grey 114, RGB scaled to [0, 1]); YOLOX's are padded at the right and
bottom and fed as BGR 0..255, as YOLOX's own ``preproc``. Boxes are mapped back to frame pixels
and clipped to the frame. Nothing is downloaded: the model is a file you give.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from polycepta.structures import BoxTable, PolyceptaError

LAYOUTS = ("auto", "v8", "v5", "yolox", "yolox-raw")
STRIDES = (8, 16, 32)  # the grids of the v5 and YOLOX heads
PAD_VALUE = 114  # the grey of the YOLO exporters' letterbox
DEFAULT_INPUT = 640  # input side when the model's input size is dynamic


@dataclass(frozen=True)
class YoloConfig:
    """Decoding of a YOLO ONNX detector.

    Attributes:
        classes: class indices kept (COCO: 0 = person); empty keeps every class.
        min_score: detections scoring below this are dropped.
        nms_iou: non-maximum suppression (per class): a box overlapping a better one of its
            class with IoU above this is dropped.
        layout: "v8" ``(1, 4 + nc, N)``, "v5" ``(1, N, 5 + nc)``, "yolox" (decoded) or
            "yolox-raw" (grid offsets) ``(1, N, 5 + nc)``, or "auto": v8 when the second axis
            is the shorter one (more candidates than channels), YOLOX when N is one candidate
            per grid cell (raw when a width or height is negative: a log), else v5.
        max_detections: at most this many boxes per frame, best first.
    """

    classes: tuple[int, ...] = (0,)
    min_score: float = 0.25
    nms_iou: float = 0.45
    layout: str = "auto"
    max_detections: int = 300

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise PolyceptaError(f"YOLO layout must be one of {', '.join(LAYOUTS)}")
        if not 0 <= self.min_score <= 1 or not 0 < self.nms_iou <= 1:
            raise PolyceptaError("YOLO min_score must lie in [0, 1] and nms_iou in (0, 1]")


def letterbox(
    image: np.ndarray, size: tuple[int, int], yolox: bool = False
) -> tuple[np.ndarray, float, np.ndarray]:
    """image (H, W, 3) uint8 RGB -> (input (1, 3, h, w) float32, scale, pad (2,) x, y pixels
    added on the left and top); ``size`` is the network's (h, w). v5 / v8: centred, RGB in
    [0, 1]; ``yolox``: at the top left, BGR in 0..255."""
    h, w = size
    scale = min(h / image.shape[0], w / image.shape[1])
    new_w, new_h = round(image.shape[1] * scale), round(image.shape[0] * scale)
    resized = cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    pad = np.array([0, 0]) if yolox else np.array([(w - new_w) // 2, (h - new_h) // 2])
    canvas = np.full((h, w, 3), PAD_VALUE, np.uint8)
    canvas[pad[1] : pad[1] + new_h, pad[0] : pad[0] + new_w] = resized
    if yolox:
        return canvas[:, :, ::-1].transpose(2, 0, 1)[None].astype(np.float32), scale, pad
    tensor = canvas.transpose(2, 0, 1)[None].astype(np.float32) / 255.0
    return tensor, scale, pad


def grid_cells(size: tuple[int, int]) -> int:
    """Candidates of an anchor-free head (YOLOX, v8) on an (h, w) input: one per cell of the
    stride 8, 16 and 32 grids."""
    return sum((size[0] // s) * (size[1] // s) for s in STRIDES)


def yolox_grid_decode(rows: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """YOLOX's raw rows (N, 5 + nc) (x, y offsets in cells, log w, h) -> rows with centre x,
    centre y, w, h in input pixels (YOLOX's ``demo_postprocess``)."""
    grids, strides = [], []
    for s in STRIDES:
        ys, xs = np.mgrid[: size[0] // s, : size[1] // s]
        grids.append(np.stack([xs.ravel(), ys.ravel()], axis=1))
        strides.append(np.full((xs.size, 1), s))
    grid, stride = np.concatenate(grids), np.concatenate(strides)
    if len(grid) != len(rows):
        raise PolyceptaError(
            f"a raw YOLOX output has one row per grid cell ({len(grid)} for an input of "
            f"{size[0]}x{size[1]}), got {len(rows)}"
        )
    out = rows.copy()
    out[:, :2] = (rows[:, :2] + grid) * stride
    out[:, 2:4] = np.exp(rows[:, 2:4]) * stride
    return out


def resolve_layout(output: np.ndarray, config: YoloConfig, size: tuple[int, int]) -> str:
    """The config's layout, or for "auto" the one the output's shape (1, a, b) shows."""
    if config.layout != "auto":
        return config.layout
    if output.shape[1] < output.shape[2]:
        return "v8"
    if output.shape[1] == grid_cells(size):
        return "yolox-raw" if (output[0, :, 2:4] < 0).any() else "yolox"
    return "v5"


def decode(
    output: np.ndarray, config: YoloConfig, size: tuple[int, int] = (DEFAULT_INPUT,) * 2
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A YOLO output (1, 4 + nc, N) or (1, N, 5 + nc) of an input of ``size`` (h, w) ->
    boxes (n, 4) x1 y1 x2 y2 in input pixels, scores (n,), classes (n,) int, after the score
    threshold, class filter and NMS."""
    out = np.asarray(output, dtype=np.float32)
    if out.ndim != 3 or out.shape[0] != 1:
        raise PolyceptaError(f"a YOLO output must be (1, C, N) or (1, N, C), got {out.shape}")
    layout = resolve_layout(out, config, size)
    if layout == "v8":
        rows = out[0].T  # (N, 4 + nc)
        class_scores = rows[:, 4:]
    else:
        rows = yolox_grid_decode(out[0], size) if layout == "yolox-raw" else out[0]
        class_scores = rows[:, 4:5] * rows[:, 5:]  # (N, 5 + nc): objectness x class
    if class_scores.shape[1] == 0:
        raise PolyceptaError(f"a YOLO output with no class scores: {out.shape} ({layout})")
    cls = class_scores.argmax(axis=1)
    score = class_scores[np.arange(len(cls)), cls]
    keep = score >= config.min_score
    if config.classes:
        keep &= np.isin(cls, config.classes)
    cx, cy, w, h = rows[keep, :4].T
    boxes = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1)
    score, cls = score[keep], cls[keep]
    chosen = nms(boxes, score, cls, config.nms_iou)[: config.max_detections]
    return boxes[chosen].astype(np.float64), score[chosen].astype(np.float64), cls[chosen]


def nms(boxes: np.ndarray, scores: np.ndarray, classes: np.ndarray, iou: float) -> np.ndarray:
    """Indices of the boxes kept by greedy per-class NMS, best score first."""
    from polycepta.boxes import iou_matrix

    order = np.argsort(-scores, kind="stable")
    overlap = iou_matrix(boxes, boxes)
    kept: list[int] = []
    for i in order:
        if all(classes[j] != classes[i] or overlap[i, j] <= iou for j in kept):
            kept.append(int(i))
    return np.array(kept, np.int64)


class YoloOnnxDetector:
    """``detector(image (H, W, 3) uint8 RGB) -> (n, 6)`` x1, y1, x2, y2, score, class rows in
    frame pixels, scores in [0, 1], best first."""

    def __init__(self, path: str | Path, config: YoloConfig | None = None, threads: int = 2):
        from polycepta.embedding.embedder import onnx_session

        self.config = config or YoloConfig()
        try:
            self.session = onnx_session(path, threads)
        except Exception as exc:  # onnxruntime raises its own types for unreadable models
            raise PolyceptaError(f"{path}: not a readable ONNX model ({exc})") from None
        self.path = Path(path)
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 4:
            raise PolyceptaError(f"{path}: a YOLO detector takes one (1, 3, H, W) input")
        if len(outputs[0].shape) != 3:
            raise PolyceptaError(
                f"{path}: not a YOLO-layout detector: its output is {outputs[0].shape}, "
                "expected (1, 4 + nc, N) or (1, N, 5 + nc)"
            )
        self.input_name = inputs[0].name
        h, w = inputs[0].shape[2:]
        # Dynamic sizes come as names or None.
        self.input_size = (
            h if isinstance(h, int) else DEFAULT_INPUT,
            w if isinstance(w, int) else DEFAULT_INPUT,
        )
        # YOLOX is fed otherwise than v5 / v8: known from the output's shape (1, N, 5 + nc).
        shape = outputs[0].shape
        self.yolox = self.config.layout.startswith("yolox") or (
            self.config.layout == "auto" and shape[1] == grid_cells(self.input_size)
            and isinstance(shape[2], int) and shape[2] < shape[1]
        )  # fmt: skip

    @property
    def min_score(self) -> float:
        """Detections scoring below this are dropped."""
        return self.config.min_score

    def __call__(self, image: np.ndarray) -> np.ndarray:
        tensor, scale, pad = letterbox(image, self.input_size, self.yolox)
        output = self.session.run(None, {self.input_name: tensor})[0]
        try:
            boxes, scores, classes = decode(output, self.config, self.input_size)
        except PolyceptaError as exc:
            raise PolyceptaError(f"{self.path}: {exc}") from None
        boxes = (boxes - np.tile(pad, 2)) / scale
        height, width = image.shape[:2]
        boxes = np.clip(boxes, 0, [width, height, width, height])
        return np.concatenate([boxes, scores[:, None], classes[:, None]], axis=1)


def detect_frames(frames, detector, progress: bool = False) -> BoxTable:
    """Run ``detector`` on every ``(frame, image)`` of ``frames``: detections as read from a
    det.txt (1-based frames, track id -1, class -1: the kept classes are the config's)."""
    from tqdm import tqdm

    total = len(frames) if hasattr(frames, "__len__") else None
    parts = []
    for frame, image in tqdm(frames, desc="detect", unit="frame", disable=not progress,
                             total=total):  # fmt: skip
        rows = detector(image)
        parts.append(np.column_stack([np.full(len(rows), frame), rows]))
    table = np.concatenate(parts) if parts else np.zeros((0, 7))
    n = len(table)
    return BoxTable(
        frame=table[:, 0].astype(np.int64),
        track_id=np.full(n, -1),
        box=table[:, 1:5],
        score=table[:, 5],
        cls=np.full(n, -1),
        visibility=np.ones(n),
    )
