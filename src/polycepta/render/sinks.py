"""Where rendered frames go, by the suffix of the output: a video (mp4v, read back to check
it opens), a GIF within a size budget, or a folder of numbered JPEG frames. Every output
goes to a temporary name next to it and is moved into place only when complete."""

from __future__ import annotations

import io
import math
import os
import re
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np
from PIL import Image

from polycepta.io.files import temp_beside
from polycepta.render.config import RenderConfig
from polycepta.structures import PolyceptaError

VIDEO_SUFFIXES = (".mp4", ".avi")
GIF_SUFFIX = ".gif"
VIDEO_FOURCC = "mp4v"  # MPEG-4 part 2: in every opencv-python wheel's FFmpeg, plays in browsers
# GIF: players treat frame delays under 20 ms as 100 ms, so never go above 50 frames/s. The size
# is planned from one frame encoded alone, which overestimates the per-frame cost of a sequence
# by ~10-15 % (Pillow stores later frames as their changed region only): that is the margin.
GIF_MAX_FPS = 50.0
GIF_DELAY_STEP_MS = 10  # GIF frame delays are whole hundredths of a second
GIF_PLAN_STEPS = 3  # downscale-and-measure rounds before falling back on skipping frames
FOLDER_FRAME = re.compile(r"[0-9]{6}\.jpg")  # the only files a folder output may replace
Size = tuple[int, int]  # (width, height) of output frames, as OpenCV takes them


def even_size(width: int, height: int, max_width: int | None) -> Size:
    """Output (width, height) for a frame: downscaled to max_width, both even (the MPEG-4
    encoder needs even sizes, and one size for every format keeps outputs comparable)."""
    scale = min(1.0, max_width / width) if max_width is not None else 1.0
    return max(2, round(width * scale) // 2 * 2), max(2, round(height * scale) // 2 * 2)


# --------------------------------------------------------------------------- GIF planning


def _gif_frame(image: np.ndarray) -> Image.Image:
    """(H, W, 3) RGB -> a palette image with its own 256 colours.

    Fast octree: ~30x faster than median cut on 768x576 video frames and its files are ~35 %
    smaller. No dithering: dithered noise inflates the LZW size and frays thin box lines.
    """
    return Image.fromarray(image).quantize(
        colors=256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE
    )


def gif_bytes(image: np.ndarray) -> int:
    buffer = io.BytesIO()
    _gif_frame(image).save(buffer, format="GIF")
    return buffer.tell()


def plan_gif(
    frame_bytes: Callable[[int], int], width: int, n_frames: int, fps: float, config: RenderConfig
) -> tuple[int, int]:
    """Choose a GIF's width and frame stride so ``n_frames`` fit ``config.gif_max_bytes``.

    Args:
        frame_bytes: the GIF size of one typical frame encoded at a given width.
        width: the width frames would have without the budget.
    Returns:
        (width, stride): frames are downscaled first (no narrower than ``gif_min_width``); only
        if that is not enough every ``stride``-th frame is kept, and the width is then raised
        again as far as the fewer frames allow. The stride also keeps the frame rate at most
        GIF_MAX_FPS.
    """
    budget = config.gif_max_bytes
    floor = min(width, config.gif_min_width)

    def fit(count: int) -> tuple[int, int]:
        fitted, size = width, frame_bytes(width)
        for _ in range(GIF_PLAN_STEPS):
            if size * count <= budget or fitted <= floor:
                break
            # GIF size grows about with the pixel count (width squared), a bit slower in
            # practice, hence the few re-measured steps.
            fitted = max(floor, int(fitted * math.sqrt(budget / (size * count))))
            size = frame_bytes(fitted)
        return fitted, size

    fitted, size = fit(n_frames)
    stride = max(math.ceil(size * n_frames / budget), math.ceil(fps / GIF_MAX_FPS), 1)
    if stride > 1:
        wider, wider_size = fit(math.ceil(n_frames / stride))
        if wider_size * math.ceil(n_frames / stride) <= budget:
            fitted = max(fitted, wider)
    return fitted, stride


# --------------------------------------------------------------------------- frames out


class Sink(Protocol):
    """Where rendered frames go; ``finish`` moves the output into place, ``discard`` cleans up."""

    def add(self, frame: int, image: np.ndarray) -> None: ...

    def finish(self) -> Path: ...

    def discard(self) -> None: ...


class VideoSink(Sink):
    def __init__(self, out: Path, fps: float, size: tuple[int, int]):
        self.out, self.size, self.count = out, size, 0
        # The temporary name keeps the suffix: OpenCV picks the container from it.
        self.tmp = temp_beside(out, f".tmp{out.suffix}")
        self.writer = cv2.VideoWriter(
            str(self.tmp), cv2.VideoWriter_fourcc(*VIDEO_FOURCC), fps, size
        )
        if not self.writer.isOpened():
            self.discard()
            raise PolyceptaError(
                f"{out}: OpenCV cannot write {out.suffix} video with the {VIDEO_FOURCC} codec "
                "(no FFmpeg video writer in this OpenCV build?); write a .gif or a folder instead"
            )

    def add(self, frame: int, image: np.ndarray) -> None:
        self.writer.write(cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        self.count += 1

    def finish(self) -> Path:
        self.writer.release()
        capture = cv2.VideoCapture(str(self.tmp))
        try:
            readable = capture.isOpened() and capture.read()[0]
            count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
            size = (
                int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)),
                int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            )
        finally:
            capture.release()
        if not readable or count != self.count or size != self.size:
            self.discard()
            raise PolyceptaError(
                f"{self.out}: the written video does not read back (readable={bool(readable)}, "
                f"{count} of {self.count} frames, size {size[0]}x{size[1]} for "
                f"{self.size[0]}x{self.size[1]})"
            )
        os.replace(self.tmp, self.out)
        return self.out

    def discard(self) -> None:
        self.writer.release()
        self.tmp.unlink(missing_ok=True)


class GifSink(Sink):
    def __init__(self, out: Path, fps: float):
        self.out, self.fps = out, fps
        self.frames: list[Image.Image] = []

    def add(self, frame: int, image: np.ndarray) -> None:
        self.frames.append(_gif_frame(image))

    def finish(self) -> Path:
        if not self.frames:
            raise PolyceptaError(f"{self.out}: no frames to write")
        tmp = temp_beside(self.out, ".tmp.gif")
        try:
            self.frames[0].save(
                tmp,
                format="GIF",
                save_all=True,
                append_images=self.frames[1:],
                duration=GIF_DELAY_STEP_MS * round(1000.0 / self.fps / GIF_DELAY_STEP_MS),
                loop=0,  # forever
            )
            os.replace(tmp, self.out)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return self.out

    def discard(self) -> None:
        self.frames.clear()


class FolderSink(Sink):
    """Numbered JPEGs in a temporary folder that replaces ``out``; an existing ``out`` is only
    replaced when it holds nothing but such frames, so a user's folder is never deleted."""

    def __init__(self, out: Path, quality: int):
        self.out, self.quality = out, quality
        if out.exists():
            if not out.is_dir():
                raise PolyceptaError(f"{out}: exists and is not a folder")
            foreign = [p.name for p in out.iterdir() if not FOLDER_FRAME.fullmatch(p.name)]
            if foreign:
                raise PolyceptaError(
                    f"{out}: folder holds other files than rendered frames (e.g. {foreign[0]}); "
                    "choose a new or empty folder"
                )
        out.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))

    def add(self, frame: int, image: np.ndarray) -> None:
        ok, data = cv2.imencode(
            ".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, self.quality]
        )
        if not ok:
            raise PolyceptaError(f"{self.out}: OpenCV could not encode frame {frame} as JPEG")
        (self.tmp / f"{frame:06d}.jpg").write_bytes(data.tobytes())

    def finish(self) -> Path:
        old = None
        if self.out.exists():
            old = self.out.parent / f"{self.tmp.name}.old"
            os.replace(self.out, old)
        os.replace(self.tmp, self.out)
        if old is not None:
            shutil.rmtree(old)
        return self.out

    def discard(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)


def output_kind(out: Path) -> str:
    """ "video", "gif" or "folder", by the suffix of ``out`` (an existing folder is a folder)."""
    suffix = out.suffix.lower()
    if out.is_dir() or not suffix:
        return "folder"
    if suffix in VIDEO_SUFFIXES:
        return "video"
    if suffix == GIF_SUFFIX:
        return "gif"
    raise PolyceptaError(
        f"{out}: cannot render to {suffix!r}; use {', '.join(VIDEO_SUFFIXES)}, {GIF_SUFFIX} or a "
        "folder name without a suffix (numbered JPEG frames)"
    )
