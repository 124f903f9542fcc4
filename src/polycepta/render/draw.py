"""One frame of results: a box per object in its id's colour, the id (and score) on a
filled tag, a fading trail of the last centres and an optional top-left caption.

Drawing calls OpenCV once per box (OpenCV has no batched coloured rectangles); colours,
geometry and trails are computed for all boxes of a frame at once.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from polycepta.render.config import RenderConfig
from polycepta.structures import BoxTable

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
