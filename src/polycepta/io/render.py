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

import io
import math
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np
from PIL import Image
from tqdm import tqdm

from polycepta.io.files import temp_beside
from polycepta.io.frames import FrameSource, ImageFolderSource, open_frames
from polycepta.structures import BoxTable, PolyceptaError, SequenceInfo

VIDEO_SUFFIXES = (".mp4", ".avi")
GIF_SUFFIX = ".gif"
VIDEO_FOURCC = "mp4v"  # MPEG-4 part 2: in every opencv-python wheel's FFmpeg, plays in browsers
DEFAULT_FPS = 25.0  # used when neither the config nor the frame source gives a frame rate

# Id colours: hue steps by the golden ratio, so consecutive ids (which tend to be alive at the
# same time) get far-apart hues; saturation and value cycle through 5 levels (found by search to
# maximise the smallest RGB distance, 49, among ids 1..50) to split hues that come back close
# together after 8, 13, 21, 34 steps (Fibonacci numbers, none a multiple of 5 below 55).
GOLDEN_RATIO_CONJUGATE = (math.sqrt(5.0) - 1.0) / 2.0
COLOUR_SATURATIONS = np.array([0.5, 0.7, 1.0, 1.0, 0.7])
COLOUR_VALUES = np.array([1.0, 1.0, 0.9, 0.7, 0.8])
# Tag text is black on light colours and white on dark ones (Rec. 601 luma, 0..255).
LIGHT_LUMA = 150.0
LUMA_WEIGHTS = np.array([0.299, 0.587, 0.114])
FONT = cv2.FONT_HERSHEY_SIMPLEX
TEXT_PAD_PX = 3  # space between tag text and the edge of its filled background
CAPTION_BACKGROUND = (0, 0, 0)
CAPTION_TEXT = (255, 255, 255)
TRAIL_MIN_ALPHA = 0.15  # opacity of the oldest trail point; the newest is opaque
PANEL_GAP_PX = 4  # dark gap between side-by-side panels
PANEL_GAP_GREY = 32
# GIF: players treat frame delays under 20 ms as 100 ms, so never go above 50 frames/s. The size
# is planned from one frame encoded alone, which overestimates the per-frame cost of a sequence
# by ~10-15 % (Pillow stores later frames as their changed region only): that is the margin.
GIF_MAX_FPS = 50.0
GIF_DELAY_STEP_MS = 10  # GIF frame delays are whole hundredths of a second
GIF_PLAN_STEPS = 3  # downscale-and-measure rounds before falling back on skipping frames
FOLDER_FRAME = re.compile(r"[0-9]{6}\.jpg")  # the only files a folder output may replace
Size = tuple[int, int]  # (width, height) of output frames, as OpenCV takes them


@dataclass(frozen=True)
class RenderConfig:
    """How results are drawn and written.

    Attributes:
        thickness: box line thickness, output pixels.
        font_scale: OpenCV Hershey font scale of the id tags and the caption (0.5 ~ 12 px high).
        text_thickness: stroke width of the text, pixels.
        trail_length: how many frames of centre history to draw as a fading line behind each
            visible id (the current frame included); 0 or 1 draws no trail.
        trail_thickness: trail line width, pixels.
        max_width: frames wider than this are downscaled (aspect kept) before drawing; None
            keeps the full size. 960 halves 1920-wide MOT17/20 frames.
        fps: output frame rate; None uses the frame source's rate (e.g. seqinfo.ini frameRate).
        show_score: add the score to each id tag ("7 0.93").
        show_frame: add the frame number to the caption.
        gif_max_bytes: size budget of a GIF; frames are downscaled (down to gif_min_width), then
            subsampled in time, to fit it. 5 MB keeps a GIF easy to attach or embed.
        gif_min_width: a GIF is never downscaled below this width to meet the budget.
        jpeg_quality: quality of the JPEG frames of a folder output (OpenCV's 0..100).
    """

    thickness: int = 2
    font_scale: float = 0.5
    text_thickness: int = 1
    trail_length: int = 20
    trail_thickness: int = 2
    max_width: int | None = 960
    fps: float | None = None
    show_score: bool = False
    show_frame: bool = True
    gif_max_bytes: int = 5_000_000
    gif_min_width: int = 320
    jpeg_quality: int = 90

    def __post_init__(self) -> None:
        for name in ("thickness", "text_thickness", "trail_thickness", "gif_max_bytes"):
            if getattr(self, name) < 1:
                raise ValueError(f"RenderConfig.{name} must be >= 1")
        if self.font_scale <= 0:
            raise ValueError("RenderConfig.font_scale must be > 0")
        if self.trail_length < 0:
            raise ValueError("RenderConfig.trail_length must be >= 0")
        if self.max_width is not None and self.max_width < 16:
            raise ValueError("RenderConfig.max_width must be >= 16 (or None)")
        if self.gif_min_width < 16:
            raise ValueError("RenderConfig.gif_min_width must be >= 16")
        if self.fps is not None and not self.fps > 0:
            raise ValueError("RenderConfig.fps must be > 0 (or None)")
        if not 0 <= self.jpeg_quality <= 100:
            raise ValueError("RenderConfig.jpeg_quality must lie in 0..100")


# --------------------------------------------------------------------------- colours


def id_colours(track_ids: np.ndarray) -> np.ndarray:
    """(k,) int ids -> (k, 3) uint8 RGB colours; the same id always gets the same colour."""
    ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
    if len(ids) == 0:
        return np.zeros((0, 3), np.uint8)
    hue = (ids * GOLDEN_RATIO_CONJUGATE) % 1.0
    level = ids % len(COLOUR_SATURATIONS)
    hsv = np.stack([hue * 360.0, COLOUR_SATURATIONS[level], COLOUR_VALUES[level]], axis=-1)
    rgb = cv2.cvtColor(hsv.astype(np.float32)[None], cv2.COLOR_HSV2RGB)[0]
    return np.round(rgb * 255.0).astype(np.uint8)


def id_colour(track_id: int) -> tuple[int, int, int]:
    """The (r, g, b) colour of one track id (see :func:`id_colours`)."""
    r, g, b = id_colours(np.array([track_id]))[0]
    return int(r), int(g), int(b)


def _text_colours(background: np.ndarray) -> np.ndarray:
    """(k, 3) uint8 backgrounds -> (k, 3) black or white text colours that stand out on them."""
    light = background.astype(np.float64) @ LUMA_WEIGHTS > LIGHT_LUMA
    return np.repeat(np.where(light, 0, 255).astype(np.uint8)[:, None], 3, axis=1)


# --------------------------------------------------------------------------- drawing


def _tuple(colour: np.ndarray) -> tuple[int, int, int]:
    return int(colour[0]), int(colour[1]), int(colour[2])


def _text_tag(
    image: np.ndarray,
    text: str,
    anchor: tuple[int, int],
    background: tuple[int, int, int],
    foreground: tuple[int, int, int],
    config: RenderConfig,
    above: bool,
) -> None:
    """Draw ``text`` on a filled box whose bottom-left (above=True) or top-left corner is at
    ``anchor``; falls back inside the image when it would leave it."""
    (text_w, text_h), baseline = cv2.getTextSize(
        text, FONT, config.font_scale, config.text_thickness
    )
    tag_w, tag_h = text_w + 2 * TEXT_PAD_PX, text_h + baseline + 2 * TEXT_PAD_PX
    height, width = image.shape[:2]
    x, y = anchor
    top = y - tag_h if above and y - tag_h >= 0 else y
    top = int(np.clip(top, 0, max(height - tag_h, 0)))
    left = int(np.clip(x, 0, max(width - tag_w, 0)))
    cv2.rectangle(image, (left, top), (left + tag_w - 1, top + tag_h - 1), background, cv2.FILLED)
    origin = (left + TEXT_PAD_PX, top + TEXT_PAD_PX + text_h)
    cv2.putText(
        image, text, origin, FONT, config.font_scale, foreground, config.text_thickness, cv2.LINE_AA
    )


def _draw_trails(
    image: np.ndarray, trails: Sequence[np.ndarray], colours: np.ndarray, config: RenderConfig
) -> None:
    """Blend fading polylines into ``image`` in place: trail i, (T_i, 2) x, y oldest first, in
    colour i; the point ``a`` steps from the newest has opacity falling linearly with ``a``."""
    horizon = config.trail_length
    overlay = np.zeros_like(image)
    alpha = np.zeros(image.shape[:2], np.uint8)
    for trail, colour in zip(trails, colours, strict=True):
        points = np.round(np.asarray(trail, dtype=np.float64)[-horizon:]).astype(np.int32)
        if len(points) < 2:
            continue
        # The colour layer is drawn wider than the opacity layer so the anti-aliased edge of
        # the opacity never uncovers the black around the colour.
        cv2.polylines(overlay, [points], False, _tuple(colour), config.trail_thickness + 2)
        age = np.arange(len(points) - 1, 0, -1)  # of each segment's newer end, oldest first
        opacity = 255.0 * (1.0 - (1.0 - TRAIL_MIN_ALPHA) * age / horizon)
        for start, end, value in zip(points[:-1], points[1:], opacity, strict=True):
            start_xy, end_xy = (int(start[0]), int(start[1])), (int(end[0]), int(end[1]))
            cv2.line(alpha, start_xy, end_xy, int(value), config.trail_thickness, cv2.LINE_AA)
    drawn = alpha > 0
    if drawn.any():
        weight = alpha[drawn, None].astype(np.float32) / 255.0
        blended = image[drawn] * (1.0 - weight) + overlay[drawn] * weight
        image[drawn] = np.round(blended).astype(np.uint8)


def draw_caption(image: np.ndarray, text: str, config: RenderConfig) -> None:
    """Draw ``text`` in the top-left corner of ``image`` (in place), white on black."""
    _text_tag(image, text, (0, 0), CAPTION_BACKGROUND, CAPTION_TEXT, config, above=False)


def draw_tracks(
    image: np.ndarray,
    boxes: np.ndarray,
    ids: np.ndarray,
    config: RenderConfig | None = None,
    scores: np.ndarray | None = None,
    trails: Sequence[np.ndarray] | None = None,
    label: str | None = None,
) -> np.ndarray:
    """Draw the tracks of one frame onto a copy of ``image``.

    Args:
        image: (H, W, 3) uint8 RGB; not modified.
        boxes: (k, 4) x1, y1, x2, y2 in pixels of ``image``.
        ids: (k,) int track ids, giving the colours (:func:`id_colours`) and tag text.
        scores: (k,) floats, shown in the tags when ``config.show_score``.
        trails: k arrays (T_i, 2) of past centres x, y, oldest first (the current centre last),
            drawn as fading lines under the boxes; the last ``config.trail_length`` are used.
        label: caption drawn in the top-left corner (e.g. "polycepta  frame 12").
    Returns:
        (H, W, 3) uint8 RGB, the drawn copy.
    """
    config = config or RenderConfig()
    image = np.ascontiguousarray(image, dtype=np.uint8).copy()
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) image, got shape {image.shape}")
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    if len(ids) != len(boxes):
        raise ValueError(f"{len(boxes)} boxes but {len(ids)} ids")
    colours = id_colours(ids)
    if trails is not None and config.trail_length >= 2:
        _draw_trails(image, trails, colours, config)
    height, width = image.shape[:2]
    # Clip far-off coordinates (results are never clipped) so they fit OpenCV's int32 maths.
    limits = np.array([width, height, width, height], dtype=np.float64)
    corners = np.round(np.clip(boxes, -limits, 2 * limits)).astype(np.int64)
    for (x1, y1, x2, y2), colour in zip(corners, colours, strict=True):
        cv2.rectangle(image, (x1, y1), (x2, y2), _tuple(colour), config.thickness, cv2.LINE_8)
    if config.show_score and scores is not None:
        scores = np.asarray(scores, dtype=np.float64).reshape(-1)
        texts = [f"{i} {s:.2f}" for i, s in zip(ids, scores, strict=True)]
    else:
        texts = [str(i) for i in ids]
    # Tags go on top of every box (drawn after all of them) so none is hidden by a neighbour.
    text_colours = _text_colours(colours)
    tag_x = corners[:, 0] - config.thickness // 2
    tag_y = corners[:, 1] - config.thickness // 2
    for text, x, y, colour, text_colour in zip(
        texts, tag_x, tag_y, colours, text_colours, strict=True
    ):
        _text_tag(image, text, (int(x), int(y)), _tuple(colour), _tuple(text_colour), config, True)
    if label:
        draw_caption(image, label, config)
    return image


def side_by_side(
    images: Sequence[np.ndarray],
    labels: Sequence[str] | None = None,
    config: RenderConfig | None = None,
) -> np.ndarray:
    """Panels next to each other, left to right, with a dark gap between them.

    Args:
        images: (H_i, W_i, 3) uint8 RGB; each is resized to the first one's height H (aspect
            kept).
        labels: one caption per panel, drawn in its top-left corner; None draws none.
    Returns:
        (H, sum of resized widths + gap * (len(images) - 1), 3) uint8 RGB.
    """
    if not images:
        raise ValueError("side_by_side needs at least one image")
    if labels is not None and len(labels) != len(images):
        raise ValueError(f"{len(images)} images but {len(labels)} labels")
    config = config or RenderConfig()
    height = images[0].shape[0]
    gap = np.full((height, PANEL_GAP_PX, 3), PANEL_GAP_GREY, np.uint8)
    parts: list[np.ndarray] = []
    for index, image in enumerate(images):
        if image.shape[0] != height:
            new_width = max(1, round(image.shape[1] * height / image.shape[0]))
            image = cv2.resize(image, (new_width, height), interpolation=cv2.INTER_AREA)
        else:
            image = image.copy()
        if labels is not None and labels[index]:
            draw_caption(image, labels[index], config)
        parts.extend([gap, image] if parts else [image])
    return np.concatenate(parts, axis=1)


# --------------------------------------------------------------------------- per-sequence painting


class TrackPainter:
    """Draws the rows of one BoxTable onto frames, with trails.

    Trails are found once for the whole table: rows sorted by (id, frame) put each id's history
    in one run, so the trail of a row is the run's slice from the first row less than
    ``trail_length`` frames older up to the row itself.
    """

    def __init__(self, results: BoxTable, config: RenderConfig):
        self.results = results
        self.config = config
        order = np.lexsort((results.frame, results.track_id))
        self._centres = (results.box[order, :2] + results.box[order, 2:]) / 2.0  # (N, 2)
        self._position = np.empty(len(results), np.int64)  # row -> index in sorted order
        self._position[order] = np.arange(len(results))
        self._trail_start = np.zeros(len(results), np.int64)
        if len(results) and config.trail_length >= 2:
            rank = np.unique(results.track_id, return_inverse=True)[1].reshape(-1)[order]
            # One increasing key per (id, frame); the span keeps ids' key ranges apart even
            # after subtracting a trail length.
            span = int(results.frame.max()) + config.trail_length + 1
            key = rank * span + results.frame[order]
            self._trail_start = np.searchsorted(key, key - (config.trail_length - 1), "left")

    def paint(
        self, frame: int, image: np.ndarray, scale: np.ndarray, label: str | None
    ) -> np.ndarray:
        """The rows of ``frame`` drawn on ``image`` (H, W, 3), whose pixels are the result
        coordinates times ``scale`` (2,) x, y."""
        rows = self.results.rows_at(frame)
        box_scale = np.tile(scale, 2)
        trails = None
        if self.config.trail_length >= 2:
            ends = self._position[rows]
            starts = self._trail_start[ends]
            trails = [self._centres[s : e + 1] * scale for s, e in zip(starts, ends, strict=True)]
        return draw_tracks(
            image,
            self.results.box[rows] * box_scale,
            self.results.track_id[rows],
            self.config,
            scores=self.results.score[rows],
            trails=trails,
            label=label,
        )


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


def _even_size(width: int, height: int, max_width: int | None) -> Size:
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


def _gif_bytes(image: np.ndarray) -> int:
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


class _Sink(Protocol):
    """Where rendered frames go; ``finish`` moves the output into place, ``discard`` cleans up."""

    def add(self, frame: int, image: np.ndarray) -> None: ...

    def finish(self) -> Path: ...

    def discard(self) -> None: ...


def _temporary_name(out: Path, suffix: str) -> Path:
    return temp_beside(out, suffix)


class _VideoSink(_Sink):
    def __init__(self, out: Path, fps: float, size: tuple[int, int]):
        self.out, self.size, self.count = out, size, 0
        # The temporary name keeps the suffix: OpenCV picks the container from it.
        self.tmp = _temporary_name(out, f".tmp{out.suffix}")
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


class _GifSink(_Sink):
    def __init__(self, out: Path, fps: float):
        self.out, self.fps = out, fps
        self.frames: list[Image.Image] = []

    def add(self, frame: int, image: np.ndarray) -> None:
        self.frames.append(_gif_frame(image))

    def finish(self) -> Path:
        if not self.frames:
            raise PolyceptaError(f"{self.out}: no frames to write")
        tmp = _temporary_name(self.out, ".tmp.gif")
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


class _FolderSink(_Sink):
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
            return _gif_bytes(compose(first_frame, first_image, size_for(width, height, gif_width)))

        gif_width, stride = plan_gif(frame_bytes, size[0], len(frames), fps, config)
        size = size_for(width, height, gif_width)
        frames = frames[::stride]
    output_fps = fps / stride
    if kind == "video":
        sink: _Sink = _VideoSink(out, output_fps, size)
    elif kind == "gif":
        sink = _GifSink(out, output_fps)
    else:
        sink = _FolderSink(out, config.jpeg_quality)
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
    return _render(out, source, frame_numbers, compose, _even_size, config, progress)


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
        panel_w, panel_h = _even_size(width, height, each)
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
