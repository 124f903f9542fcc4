"""Tracking results drawn onto their frames, for people to look at.

:func:`draw_tracks` draws one frame: a box per object in its id's colour, the id (and score) on
a filled tag, a fading trail of the last centres and an optional top-left caption.
:func:`render_sequence` draws a whole sequence and writes it by the suffix of ``out``:

* ``.mp4`` / ``.avi``: cv2.VideoWriter with the mp4v codec; the file is read back with
  cv2.VideoCapture to check it opens with the expected frame count and size;
* ``.gif``: Pillow, an adaptive 256-colour palette per frame, looping forever; frames are
  downscaled and then subsampled so the file stays within ``RenderConfig.gif_max_bytes``;
* no suffix (or an existing folder): numbered JPEG frames ``000001.jpg`` named by frame.

Frames are downscaled to ``RenderConfig.max_width`` *before* drawing, so lines and text keep
their configured pixel sizes in the output. Every output goes to a temporary name next to
``out`` and is moved into place with ``os.replace`` only when complete. Frames without results
are written as they are (with the caption).

Drawing calls OpenCV once per box (OpenCV has no batched coloured rectangles); colours,
geometry and trails are computed for all boxes of a frame at once.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from polycepta.io.frames import FrameSource, ImageFolderSource, open_frames
from polycepta.render.config import RenderConfig
from polycepta.render.draw import PANEL_GAP_PX, TrackPainter, side_by_side
from polycepta.render.sinks import (
    FolderSink,
    GifSink,
    Sink,
    Size,
    VideoSink,
    even_size,
    gif_bytes,
    output_kind,
    plan_gif,
)
from polycepta.structures import BoxTable, PolyceptaError, SequenceInfo

DEFAULT_FPS = 25.0  # used when neither the config nor the frame source gives a frame rate


# --------------------------------------------------------------------------- frames in


def _frame_source(frames: FrameSource | SequenceInfo | str | Path) -> FrameSource:
    if isinstance(frames, SequenceInfo | str | Path):
        return open_frames(frames)
    return frames


def _source_fps(source: FrameSource) -> float:
    info = getattr(source, "info", None)
    if info is not None:
        return float(info.frame_rate)
    rate = getattr(source, "frame_rate", None)
    return float(rate) if rate else DEFAULT_FPS


def _frame_numbers(source: FrameSource, frame_range: tuple[int, int] | None) -> range:
    """1-based frames to render (before GIF subsampling)."""
    total = len(source)
    first, last = frame_range if frame_range is not None else (1, total)
    if first < 1 or last < first:
        raise PolyceptaError(f"bad frame range {first}-{last}: need 1 <= first <= last")
    if first > total:
        raise PolyceptaError(f"frame range starts at {first} but the frames end at {total}")
    return range(first, min(last, total) + 1)


def _read_frames(source: FrameSource, frames: range) -> Iterator[tuple[int, np.ndarray]]:
    """(frame, (H, W, 3) image) for the frames in ``frames``; image folders are read directly,
    other sources are decoded in order and skipped through."""
    if isinstance(source, ImageFolderSource):
        for frame in frames:
            yield frame, source.read(frame)
        return
    wanted = set(frames)
    for frame, image in source:
        if frame > frames[-1]:
            return
        if frame in wanted:
            yield frame, image


# --------------------------------------------------------------------------- sequences


def _render(
    out: Path,
    source: FrameSource,
    frames: range,
    compose: Callable[[int, np.ndarray, Size], np.ndarray],
    size_for: Callable[[int, int, int | None], Size],
    config: RenderConfig,
    progress: bool,
) -> Path:
    """Shared loop: plan the output size (and GIF stride), compose each frame, write it.

    ``size_for(W, H, max_width)`` gives the output size for W x H input frames;
    ``compose(frame, image, size)`` turns an input frame into an output frame of exactly
    ``size``.
    """
    kind = output_kind(out)
    fps = config.fps or _source_fps(source)
    reader = _read_frames(source, frames)
    first = next(reader, None)
    reader.close()  # releases a video capture now, not when garbage collected
    if first is None:
        raise PolyceptaError(
            f"{out}: the frame source yielded no frames in {frames[0]}-{frames[-1]}"
        )
    first_frame, first_image = first
    height, width = first_image.shape[:2]
    size = size_for(width, height, config.max_width)
    stride = 1
    if kind == "gif":

        def frame_bytes(gif_width: int) -> int:
            return gif_bytes(compose(first_frame, first_image, size_for(width, height, gif_width)))

        gif_width, stride = plan_gif(frame_bytes, size[0], len(frames), fps, config)
        size = size_for(width, height, gif_width)
        frames = frames[::stride]
    output_fps = fps / stride
    if kind == "video":
        sink: Sink = VideoSink(out, output_fps, size)
    elif kind == "gif":
        sink = GifSink(out, output_fps)
    else:
        sink = FolderSink(out, config.jpeg_quality)
    try:
        with tqdm(total=len(frames), disable=not progress, unit="frame", desc=out.name) as bar:
            for frame, image in _read_frames(source, frames):
                sink.add(frame, compose(frame, image, size))
                bar.update()
        return sink.finish()
    except BaseException:
        sink.discard()
        raise


def _resized(image: np.ndarray, size: Size) -> tuple[np.ndarray, np.ndarray]:
    """``image`` at ``size`` (width, height) and the (2,) x, y scale from its pixels."""
    height, width = image.shape[:2]
    scale = np.array([size[0] / width, size[1] / height])
    if (width, height) != size:
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    return image, scale


def _caption(label: str | None, frame: int, config: RenderConfig) -> str | None:
    parts = [label] if label else []
    if config.show_frame:
        parts.append(f"frame {frame}")
    return "  ".join(parts) or None


def render_sequence(
    results: BoxTable,
    frames: FrameSource | SequenceInfo | str | Path,
    out: str | Path,
    config: RenderConfig | None = None,
    progress: bool = True,
    frame_range: tuple[int, int] | None = None,
    label: str | None = None,
) -> Path:
    """Draw ``results`` on their frames and write them to ``out`` (format by suffix, see the
    module doc).

    Args:
        results: boxes with track ids, frames 1-based, in the frames' pixel coordinates.
        frames: a frame source, a SequenceInfo, or a path for :func:`open_frames`.
        frame_range: (first, last) 1-based inclusive; None renders every frame.
        label: caption text (e.g. the cue name), followed by the frame number when
            ``config.show_frame``.
    Returns:
        ``out``. Errors reading frames (InputError naming the file) propagate and leave no
        partial output.
    """
    config = config or RenderConfig()
    out = Path(out)
    source = _frame_source(frames)
    painter = TrackPainter(results, config)

    def compose(frame: int, image: np.ndarray, size: Size) -> np.ndarray:
        image, scale = _resized(image, size)
        return painter.paint(frame, image, scale, _caption(label, frame, config))

    frame_numbers = _frame_numbers(source, frame_range)
    return _render(out, source, frame_numbers, compose, even_size, config, progress)


def render_comparison(
    results_by_name: dict[str, BoxTable],
    frames: FrameSource | SequenceInfo | str | Path,
    out: str | Path,
    config: RenderConfig | None = None,
    progress: bool = True,
    frame_range: tuple[int, int] | None = None,
) -> Path:
    """Like :func:`render_sequence`, with one panel per result set side by side, each captioned
    with its name (and the frame number). ``config.max_width`` bounds the whole output width."""
    if not results_by_name:
        raise ValueError("render_comparison needs at least one result set")
    config = config or RenderConfig()
    out = Path(out)
    source = _frame_source(frames)
    painters = {name: TrackPainter(table, config) for name, table in results_by_name.items()}
    gaps = PANEL_GAP_PX * (len(painters) - 1)

    def size_for(width: int, height: int, max_width: int | None) -> Size:
        each = None if max_width is None else max(2, (max_width - gaps) // len(painters))
        panel_w, panel_h = even_size(width, height, each)
        return panel_w * len(painters) + gaps, panel_h

    def compose(frame: int, image: np.ndarray, size: Size) -> np.ndarray:
        image, scale = _resized(image, ((size[0] - gaps) // len(painters), size[1]))
        panels = [
            painter.paint(frame, image, scale, _caption(name, frame, config))
            for name, painter in painters.items()
        ]
        return side_by_side(panels, None, config)

    frame_numbers = _frame_numbers(source, frame_range)
    return _render(out, source, frame_numbers, compose, size_for, config, progress)
