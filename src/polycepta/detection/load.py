"""Which detector an ONNX file is, and the one shipped with the package."""

from __future__ import annotations

from pathlib import Path

from polycepta.structures import InputError

SHIPPED_DETECTOR = "person_detector.onnx"  # in polycepta/models/, with PERSON_DETECTOR.md


def shipped_detector_path() -> Path | None:
    """The shipped person detector's file, or None when this installation lacks it."""
    path = Path(__file__).resolve().parent.parent / "models" / SHIPPED_DETECTOR
    return path if path.is_file() else None


def load_detector(path: Path, min_score: float | None = None, threads: int = 2, strips="auto"):
    """The detector of the ONNX file ``path``: a TF Object Detection API SSD (as shipped) or a
    YOLO-layout export; ``detector(image (H, W, 3) uint8 RGB) -> (n, 6)`` x1, y1, x2, y2,
    score, class rows in frame pixels, scores below ``min_score`` dropped (None: the kind's
    default, 0.1 for an SSD such as the shipped one, 0.25 for YOLO); ``strips`` (an SSD's):
    vertical strips detected apart ("auto": :func:`polycepta.detection.ssd_onnx.auto_strips`).
    Every error names the file."""
    from polycepta.detection.ssd_onnx import SSD_MIN_SCORE, SsdOnnxDetector, is_ssd_session
    from polycepta.detection.yolo_onnx import YoloConfig, YoloOnnxDetector

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "--detector: no such file")
    try:
        from polycepta.embedding.embedder import onnx_session

        session = onnx_session(path, threads)
    except ImportError:
        raise InputError(
            path, "running an ONNX detector needs onnxruntime: pip install 'polycepta[onnx]'"
        ) from None
    except Exception as exc:  # onnxruntime raises its own types for unreadable models
        raise InputError(path, f"not a readable ONNX model ({exc})") from None
    if is_ssd_session(session):
        cut = SSD_MIN_SCORE if min_score is None else min_score
        return SsdOnnxDetector(path, session, cut, strips=strips)
    config = YoloConfig() if min_score is None else YoloConfig(min_score=min_score)
    return YoloOnnxDetector(path, config, threads)
