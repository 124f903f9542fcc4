"""Frame sources: iterate ``(frame, image)`` over an image folder, a sequence or a video.

Every source yields ``(frame_index, image)`` with ``frame_index`` 1-based and ``image`` an
``(H, W, 3)`` uint8 RGB array.

Truncated images: OpenCV decodes a truncated JPEG into a partly grey image and only prints a
libjpeg warning, so :func:`read_image` checks the end markers itself: a JPEG must end with the
end-of-image marker ``FF D9`` (trailing zero padding allowed) and a PNG with its ``IEND`` chunk.
Anything OpenCV cannot decode, an empty file or a zero-size image is an :class:`InputError`
naming the file. Damage in the middle of a file that keeps its end marker is not detected.
"""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from polycepta.io.seqinfo import read_seqinfo
from polycepta.structures import InputError, SequenceInfo

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp")
# Taken as videos by name; any other file is still tried with OpenCV before it is refused.
VIDEO_EXTENSIONS = (
    ".mp4", ".m4v", ".avi", ".mov", ".mkv", ".webm", ".mpg", ".mpeg", ".wmv", ".flv", ".ts",
    ".3gp",
)  # fmt: skip
FFMPEG_LOG_VARIABLE, FFMPEG_QUIET = "OPENCV_FFMPEG_LOGLEVEL", "-8"  # AV_LOG_QUIET
_JPEG_START = b"\xff\xd8"
_JPEG_END = b"\xff\xd9"
_PNG_START = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"IEND\xaeB`\x82"  # the IEND chunk type and its fixed CRC


class FrameSource(Protocol):
    """What every frame source offers."""

    def __iter__(self) -> Iterator[tuple[int, np.ndarray]]: ...

    def __len__(self) -> int: ...


DECODE_FLAGS = {  # reduction factor -> OpenCV flag (JPEG is decoded at that size, ~2x faster)
    1: cv2.IMREAD_COLOR,
    2: cv2.IMREAD_REDUCED_COLOR_2,
    4: cv2.IMREAD_REDUCED_COLOR_4,
}


# Frames at least this tall are decoded at half size by default: on the 1080p shared sequences
# (MOT16-09, the MOT16 cuts) tracking scores are level with full-size decoding (HOTA 37.9 vs
# 37.8, 40.6 vs 40.6) for half the decoding time; a quarter loses 0.1-0.3 (docs/results.md).
AUTO_REDUCE_MIN_HEIGHT = 1000


def auto_decode_reduce(height: int) -> int:
    """The default decoding reduction for frames ``height`` pixels tall: 2 from
    AUTO_REDUCE_MIN_HEIGHT up, else 1."""
    return 2 if height >= AUTO_REDUCE_MIN_HEIGHT else 1


def reduced_size(height: int, width: int, reduce: int) -> tuple[int, int]:
    """(H, W) of a height x width image decoded ``reduce`` times smaller (rounded up, as
    :func:`read_image` decodes it)."""
    return -(-height // reduce), -(-width // reduce)


def read_image(path: str | Path, reduce: int = 1) -> np.ndarray:
    """Decode one image file to (H, W, 3) uint8 RGB, ``reduce`` (1, 2 or 4) times smaller on
    each side (H and W rounded up); any problem is an InputError naming it."""
    path = Path(path)
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except FileNotFoundError:
        raise InputError(path, "image not found") from None
    except OSError as err:
        raise InputError(path, f"cannot read image ({err.strerror or err})") from None
    if data.size == 0:
        raise InputError(path, "empty image file")
    head = data[:8].tobytes()
    if head.startswith(_JPEG_START) and not data.tobytes().rstrip(b"\x00").endswith(_JPEG_END):
        raise InputError(path, "truncated JPEG (no end-of-image marker)")
    if head.startswith(_PNG_START) and not data[-len(_PNG_END) :].tobytes() == _PNG_END:
        raise InputError(path, "truncated PNG (no IEND chunk)")
    if reduce not in DECODE_FLAGS:
        raise ValueError(f"reduce must be one of {sorted(DECODE_FLAGS)}, got {reduce}")
    image = cv2.imdecode(data, DECODE_FLAGS[reduce])
    if image is None or image.size == 0:
        raise InputError(path, "not a readable image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_ahead(items: Iterable, load: Callable, depth: int = 2) -> Iterator[tuple[object, object]]:
    """``(item, load(item))`` for every item, in order, with up to ``depth`` loads done ahead
    in one background thread: JPEG decoding (which releases the GIL) overlaps the caller's
    work on the frame before. An exception in ``load`` is raised here, at its item."""
    done = object()
    slots: queue.Queue = queue.Queue(maxsize=max(depth, 1))
    stop = threading.Event()

    def work() -> None:
        try:
            for item in items:
                if stop.is_set():
                    return
                slots.put((item, load(item), None))
        except BaseException as exc:  # handed to the caller, who raises it
            slots.put((None, None, exc))
            return
        slots.put((done, None, None))

    thread = threading.Thread(target=work, name="polycepta-read-ahead", daemon=True)
    thread.start()
    try:
        while True:
            item, value, error = slots.get()
            if error is not None:
                raise error
            if item is done:
                return
            yield item, value
    finally:
        stop.set()
        while thread.is_alive():  # let a blocked producer finish its put and see the stop
            try:
                slots.get_nowait()
            except queue.Empty:
                thread.join(timeout=0.01)


def list_images(folder: str | Path) -> list[Path]:
    """Image files (by extension, see IMAGE_EXTENSIONS) of a folder, sorted by name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "image folder not found")
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS)


class ImageFolderSource:
    """Frames from image files.

    Given a SequenceInfo, frame f is ``info.image_path(f)`` for f in 1..length; every file must
    exist (checked up front) and every image must be ``info.width x info.height`` (checked as it
    is read). Given a folder, its images (IMAGE_EXTENSIONS, other files ignored) in name order
    are frames 1, 2, ...
    """

    def __init__(self, folder_or_info: str | Path | SequenceInfo):
        self.info = folder_or_info if isinstance(folder_or_info, SequenceInfo) else None
        if self.info is not None:
            if self.info.image_dir is None:
                raise InputError(self.info.name, "sequence has no image folder")
            self.paths = [self.info.image_path(f) for f in range(1, self.info.length + 1)]
            missing = [p for p in self.paths if not p.is_file()]
            if missing:
                raise InputError(
                    missing[0], f"image missing ({len(missing)} of {len(self.paths)} missing)"
                )
        else:
            self.paths = list_images(folder_or_info)
            if not self.paths:
                raise InputError(folder_or_info, "no images in this folder")

    def __len__(self) -> int:
        return len(self.paths)

    def __iter__(self) -> Iterator[tuple[int, np.ndarray]]:
        for frame in range(1, len(self.paths) + 1):
            yield frame, self.read(frame)

    def read(self, frame: int) -> np.ndarray:
        """The (H, W, 3) RGB image of one 1-based frame."""
        if not 1 <= frame <= len(self.paths):
            raise IndexError(f"frame {frame} out of range 1..{len(self.paths)}")
        path = self.paths[frame - 1]
        image = read_image(path)
        if self.info is not None and image.shape[:2] != (self.info.height, self.info.width):
            raise InputError(
                path,
                f"image is {image.shape[1]}x{image.shape[0]}, seqinfo.ini says "
                f"{self.info.width}x{self.info.height}",
            )
        return image


class VideoSource:
    """Frames of a video file, decoded with cv2.VideoCapture.

    ``len()`` is the container's frame count, which some formats only estimate; iteration
    stops when decoding does.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(self.path, "video file not found")
        # FFmpeg writes its own log lines ("moov atom not found") straight to stderr, ahead of
        # our one-line error; quiet unless the user chose a level.
        os.environ.setdefault(FFMPEG_LOG_VARIABLE, FFMPEG_QUIET)
        capture = cv2.VideoCapture(str(self.path))
        opened = capture.isOpened()
        if opened:
            self.frame_rate = float(capture.get(cv2.CAP_PROP_FPS))
            self.frame_count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
            self.width = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH))
            self.height = int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
        capture.release()
        if not opened:
            raise InputError(self.path, "OpenCV cannot open this video (unknown format or codec)")

    def __len__(self) -> int:
        return self.frame_count

    def __iter__(self) -> Iterator[tuple[int, np.ndarray]]:
        capture = cv2.VideoCapture(str(self.path))
        try:
            frame = 0
            while True:
                ok, image = capture.read()
                if not ok:
                    return
                frame += 1
                yield frame, cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
        finally:
            capture.release()


def open_frames(path_or_info: str | Path | SequenceInfo) -> ImageFolderSource | VideoSource:
    """A frame source for a SequenceInfo, a sequence folder (with seqinfo.ini), an image folder
    or a video file."""
    if isinstance(path_or_info, SequenceInfo):
        return ImageFolderSource(path_or_info)
    path = Path(path_or_info)
    if path.is_dir():
        if (path / "seqinfo.ini").is_file():
            return ImageFolderSource(read_seqinfo(path / "seqinfo.ini"))
        return ImageFolderSource(path)
    if not path.exists():
        raise InputError(path, "no such file or folder")
    if path.suffix.lower() in VIDEO_EXTENSIONS:
        return VideoSource(path)
    raise InputError(
        path, f"expected a sequence or image folder or a video ({', '.join(VIDEO_EXTENSIONS)})"
    )


def check_images(info: SequenceInfo, allow_extra: bool = False) -> None:
    """Check that the image folder agrees with seqinfo.ini: one image per frame 1..length, and
    the first image is width x height.

    ``allow_extra`` accepts images beyond ``length`` (a sequence cut short by lowering seqLength
    on purpose). Raises InputError describing the first disagreement.
    """
    if info.image_dir is None:
        raise InputError(info.name, "sequence has no image folder")
    if not info.image_dir.is_dir():
        raise InputError(info.image_dir, "image folder not found")
    present = {p.name for p in info.image_dir.iterdir() if p.suffix == info.image_ext}
    expected = [info.image_path(f) for f in range(1, info.length + 1)]
    missing = [p for p in expected if p.name not in present]
    if missing:
        raise InputError(
            info.image_dir,
            f"seqinfo.ini says seqLength={info.length} but {len(missing)} of those images are "
            f"missing (first: {missing[0].name}); the folder holds {len(present)} "
            f"{info.image_ext} images",
        )
    extra = len(present) - len(expected)
    if extra and not allow_extra:
        raise InputError(
            info.image_dir,
            f"the folder holds {len(present)} {info.image_ext} images but seqinfo.ini says "
            f"seqLength={info.length}",
        )
    height, width = read_image(expected[0]).shape[:2]
    if (width, height) != (info.width, info.height):
        raise InputError(
            expected[0],
            f"image is {width}x{height}, seqinfo.ini says {info.width}x{info.height}",
        )
