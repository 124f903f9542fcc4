"""The YOLO-format ONNX detector of `track VIDEO --detector`, on tiny models exported here whose
outputs are fixed, so that every decoded box can be computed by hand."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from polycepta.cli import main
from polycepta.detection.yolo_onnx import YoloConfig, YoloOnnxDetector, decode, letterbox
from polycepta.io.mot import read_results

pytest.importorskip("onnxruntime")
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")  # the legacy exporter

# Candidates in the 64 x 64 network input: cx, cy, w, h, then a person and a second class.
# B overlaps A (IoU 15/17) and scores lower: NMS drops it. C is of class 1. The rest score 0.
CANDIDATES = np.zeros((10, 6), np.float32)
CANDIDATES[0] = [32, 32, 16, 32, 0.9, 0.05]  # A
CANDIDATES[1] = [33, 32, 16, 32, 0.8, 0.0]  # B
CANDIDATES[2] = [10, 20, 8, 8, 0.1, 0.95]  # C
FRAME_H, FRAME_W = 64, 128  # letterboxed to 64 x 64: scale 0.5, 16 rows of padding on top
A_IN_FRAME = [48.0, 0.0, 80.0, 64.0]  # ((32 - 8) / 0.5, (16 - 16) / 0.5, ...)
C_IN_FRAME = [12.0, 0.0, 28.0, 16.0]  # y1 (16 - 16) / 0.5 = 0, y2 (24 - 16) / 0.5 = 16


class FixedOutput(torch.nn.Module):
    def __init__(self, output: np.ndarray):
        super().__init__()
        self.register_buffer("output", torch.from_numpy(output))

    def forward(self, x):
        return self.output + 0.0 * x.mean()  # depends on the input, as a real model does


def v8_output() -> np.ndarray:
    return CANDIDATES.T[None].copy()  # (1, 4 + nc, N) = (1, 6, 10)


def v5_output() -> np.ndarray:
    # (1, N, 5 + nc): objectness = the best score, class probabilities one-hot.
    rows = np.zeros((10, 7), np.float32)
    rows[:, :4] = CANDIDATES[:, :4]
    rows[:, 4] = CANDIDATES[:, 4:].max(axis=1)
    rows[np.arange(10), 5 + CANDIDATES[:, 4:].argmax(axis=1)] = 1.0
    return rows[None]


def export(path, output: np.ndarray):
    model = FixedOutput(output).eval()
    torch.onnx.export(
        model, (torch.zeros(1, 3, 64, 64),), str(path), input_names=["images"], dynamo=False
    )
    return path


def test_letterbox_keeps_the_aspect_ratio_and_pads_with_grey():
    image = np.full((FRAME_H, FRAME_W, 3), 200, np.uint8)
    tensor, scale, pad = letterbox(image, (64, 64))
    assert tensor.shape == (1, 3, 64, 64) and tensor.dtype == np.float32
    assert scale == 0.5 and list(pad) == [0, 16]
    np.testing.assert_allclose(tensor[0, :, :16], 114 / 255)
    np.testing.assert_allclose(tensor[0, :, 16:48], 200 / 255)
    np.testing.assert_allclose(tensor[0, :, 48:], 114 / 255)


@pytest.mark.parametrize("make_output", [v8_output, v5_output])
def test_decode_both_layouts(make_output):
    boxes, scores, classes = decode(make_output(), YoloConfig())
    np.testing.assert_allclose(boxes, [[24, 16, 40, 48]])
    np.testing.assert_allclose(scores, [0.9], rtol=1e-6)
    assert list(classes) == [0]
    boxes, scores, classes = decode(make_output(), YoloConfig(classes=()))
    np.testing.assert_allclose(boxes, [[6, 16, 14, 24], [24, 16, 40, 48]])
    assert list(classes) == [1, 0]


@pytest.mark.parametrize("make_output", [v8_output, v5_output])
def test_exported_detector_maps_boxes_to_the_frame(tmp_path, make_output):
    detector = YoloOnnxDetector(export(tmp_path / "yolo.onnx", make_output()), threads=1)
    assert detector.input_size == (64, 64)
    rows = detector(np.zeros((FRAME_H, FRAME_W, 3), np.uint8))
    np.testing.assert_allclose(rows, [[*A_IN_FRAME, 0.9, 0]], rtol=1e-6)
    detector.config = YoloConfig(classes=(), min_score=0.5)
    rows = detector(np.zeros((FRAME_H, FRAME_W, 3), np.uint8))
    np.testing.assert_allclose(rows[:, :4], [C_IN_FRAME, A_IN_FRAME])


def _video(path, n=3):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (FRAME_W, FRAME_H))
    for _ in range(n):
        writer.write(np.zeros((FRAME_H, FRAME_W, 3), np.uint8))
    writer.release()
    return path


def test_track_video_with_a_detector(tmp_path, capsys):
    model = export(tmp_path / "yolo.onnx", v8_output())
    video, out = _video(tmp_path / "clip.avi"), tmp_path / "clip.txt"
    argv = ["track", str(video), "--detector", str(model), "--cue", "none", "--out", str(out)]
    assert main([*argv, "--quiet"]) == 0
    results = read_results(out)
    assert list(results.frame) == [1, 2, 3] and set(results.track_id) == {1}
    np.testing.assert_allclose(results.box[0], A_IN_FRAME)  # the first box is the detection


def test_track_video_without_a_detector_says_what_to_pass(tmp_path, capsys, monkeypatch):
    import polycepta.detection.load as load

    monkeypatch.setattr(load, "shipped_detector_path", lambda: None)  # an install without it
    video = _video(tmp_path / "clip.avi")
    assert main(["track", str(video), "--cue", "none", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "--det FILE" in err and "--detector FILE.onnx" in err


def yolox_raw_output() -> np.ndarray:
    """A raw YOLOX head on a 64 x 64 input: 8x8 + 4x4 + 2x2 = 84 cells; one person in the
    stride-8 cell at column 4, row 2: centre (32, 16), 16 x 16 (log 2 cells)."""
    rows = np.zeros((84, 7), np.float32)
    rows[:, 2:4] = -1.0  # small boxes everywhere else, as raw logs are
    a = 2 * 8 + 4
    rows[a] = [0.0, 0.0, np.log(2.0), np.log(2.0), 0.9, 1.0, 0.0]
    return rows[None]


def yolox_decoded_output() -> np.ndarray:
    rows = yolox_raw_output()[0].copy()
    rows[:, 2:4] = 8.0  # decoded: pixel sizes, all positive
    rows[2 * 8 + 4, :4] = [32, 16, 16, 16]
    return rows[None]


@pytest.mark.parametrize("make_output", [yolox_raw_output, yolox_decoded_output])
def test_yolox_outputs_decoded_or_not(make_output):
    from polycepta.detection.yolo_onnx import resolve_layout

    expected = "yolox-raw" if make_output is yolox_raw_output else "yolox"
    assert resolve_layout(make_output(), YoloConfig(), (64, 64)) == expected
    boxes, scores, _ = decode(make_output(), YoloConfig(), (64, 64))
    np.testing.assert_allclose(boxes, [[24, 8, 40, 24]], rtol=1e-6)
    np.testing.assert_allclose(scores, [0.9], rtol=1e-6)


def test_yolox_is_fed_bgr_0_255_padded_at_the_bottom_right():
    image = np.zeros((FRAME_H, FRAME_W, 3), np.uint8)
    image[..., 0] = 200  # red
    tensor, scale, pad = letterbox(image, (64, 64), yolox=True)
    assert scale == 0.5 and list(pad) == [0, 0]
    np.testing.assert_allclose(tensor[0, 2, :32], 200)  # red is the last channel (BGR)
    np.testing.assert_allclose(tensor[0, 0, :32], 0)
    np.testing.assert_allclose(tensor[0, :, 32:], 114)  # padding below


def test_exported_yolox_detector_maps_boxes_to_the_frame(tmp_path):
    detector = YoloOnnxDetector(export(tmp_path / "yolox.onnx", yolox_raw_output()), threads=1)
    assert detector.yolox
    rows = detector(np.zeros((FRAME_H, FRAME_W, 3), np.uint8))
    np.testing.assert_allclose(rows, [[48, 16, 80, 48, 0.9, 0]], rtol=1e-6)
