"""Rendered tracking sequences with exact ground truth, written as MOTChallenge folders.

Objects are upright, pedestrian-shaped rectangles (width ~0.4 x height) with their own texture:
two colours in a stripe, checker or diagonal pattern, a "head" band of a third colour and a dark
outline, so that an ImageNet CNN tells them apart; or, with ``figure="person"``, person figures
(head, shirt, trousers: :mod:`polycepta.data.figures`) with the background around them. They
move with constant velocity plus a small random acceleration, enter and leave through the image
borders, sometimes head for the nearest border, and are drawn far to near (taller = nearer), so
they occlude one another.

Ground truth (MOT16 layout) gives every object whose box meets the image, with ``visibility`` =
visible pixels / box area (occlusion by nearer objects' boxes and the image border both count;
boxes, not figure outlines, as in MOT16's own visibility).
Detections are noisy copies of the visible objects, with misses and false positives; scores lie
in [0, 1].

Scripted crossings (``SyntheticConfig.crossings``) send pairs of objects of clearly different
appearance and nearly equal size towards each other along the same line; at the meeting point
the far one is hidden, detections are likely missed, and with ``bounce_prob`` both turn back
instead of passing. A constant-velocity motion model predicts a pass either way, so motion alone
swaps the two identities whenever they bounce; appearance tells them apart.

Everything is deterministic given ``seed``: the same config gives byte-identical files.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from polycepta.data.synthetic_config import (
    FIGURES,
    STREAM_BACKGROUND,
    STREAM_DETECTIONS,
    STREAM_PIXELS,
    SyntheticConfig,
    camera_offset,
    crossing_scenario,
    stream_rng,
)
from polycepta.data.synthetic_motion import SyntheticObjects, box_visibility, simulate_objects
from polycepta.io.mot import write_detections, write_gt, write_seqinfo
from polycepta.structures import BoxTable, InputError

MIN_DETECTION_PX = 2.0  # detections smaller than this after clipping are dropped
# Background: a coarse random colour grid blown up to a smooth field, plus fixed grain.
BACKGROUND_GRID = (6, 8)  # rows, columns
BACKGROUND_LEVELS = (70, 180)  # mid-range grey levels, so objects stand out in any colour
BACKGROUND_GRAIN_STD = 8.0
# Detection scores: true detections score higher the more visible they are, false positives
# lower, with overlap, as a real detector's do.
TRUE_SCORE_BASE, TRUE_SCORE_PER_VISIBILITY, TRUE_SCORE_STD = 0.5, 0.45, 0.08
FALSE_SCORE_RANGE = (0.05, 0.55)
FALSE_ASPECT_RANGE = (0.3, 0.6)
SCORE_FLOOR = 0.05

__all__ = [
    "FIGURES",
    "RenderedSequence",
    "SyntheticConfig",
    "SyntheticFrames",
    "SyntheticObjects",
    "box_visibility",
    "crossing_scenario",
    "detections",
    "ground_truth",
    "render_background",
    "render_sequence",
    "simulate_objects",
    "write_sequence",
]


class RenderedSequence(NamedTuple):
    frames: SyntheticFrames
    gt: BoxTable
    det: BoxTable


class SyntheticFrames:
    """The frames of a rendered sequence, drawn on demand: ``for frame, image in frames`` yields
    1-based frames and (H, W, 3) uint8 RGB images; may be iterated any number of times."""

    def __init__(self, config: SyntheticConfig, objects: SyntheticObjects, background: np.ndarray):
        self.config = config
        self.objects = objects
        self.background = background
        self.info = config.sequence_info()
        self._draw_order = np.argsort(objects.depth, kind="stable")
        self._view_left = pan_margin(config) + camera_offset(config)  # (T,) background column

    def __len__(self) -> int:
        return self.config.n_frames

    def __iter__(self) -> Iterator[tuple[int, np.ndarray]]:
        for frame in range(1, self.config.n_frames + 1):
            yield frame, self.render(frame)

    def render(self, frame: int) -> np.ndarray:
        """The (H, W, 3) uint8 RGB image of one 1-based frame."""
        t = frame - 1
        left = self._view_left[t]
        image = self.background[:, left : left + self.config.width].copy()
        alive = self.objects.alive[t]
        for k in self._draw_order[alive[self._draw_order]]:
            _paste(image, self.objects.textures[k], self.objects.masks[k], self.objects.box[t, k])
        # Uniform integer noise with the configured std: a Gaussian draw costs 6x more.
        half_range = round(self.config.pixel_noise_std * np.sqrt(3))
        if half_range > 0:
            rng = stream_rng(self.config.seed, STREAM_PIXELS, frame)
            noise = rng.integers(-half_range, half_range + 1, image.shape, dtype=np.int16)
            image = np.clip(image + noise, 0, 255).astype(np.uint8)
        return image


def render_sequence(config: SyntheticConfig) -> RenderedSequence:
    """Simulate a sequence: lazily rendered frames, ground truth and detections.

    Returns:
        frames: SyntheticFrames (re-iterable ``(frame, image)``).
        gt: BoxTable, every object whose box meets the image (boxes not clipped, like
            MOTChallenge gt); ids 1..K in order of appearance, score (consider) 1, cls 1.
        det: BoxTable, scores in [0, 1], sorted by frame then falling score; boxes clipped to
            the image, rounded as :func:`write_sequence` writes them.
    """
    objects = simulate_objects(config)
    background = render_background(config)
    gt = ground_truth(objects)
    det = detections(config, objects, gt)
    return RenderedSequence(SyntheticFrames(config, objects, background), gt, det)


def write_sequence(root: str | Path, config: SyntheticConfig, overwrite: bool = False) -> Path:
    """Write ``<root>/<config.name>/`` as a MOTChallenge sequence (``seqinfo.ini``,
    ``img1/000001.jpg``..., ``gt/gt.txt``, ``det/det.txt``) and return that folder.

    An existing non-empty folder is an InputError unless ``overwrite``; then its images,
    seqinfo.ini, gt and det are replaced (nothing else in it is touched).
    """
    folder = Path(root) / config.name
    if folder.exists() and any(folder.iterdir()):
        if not overwrite:
            raise InputError(folder, "already exists and is not empty (pass overwrite to replace)")
        shutil.rmtree(folder / "img1", ignore_errors=True)
    image_dir = folder / "img1"
    image_dir.mkdir(parents=True, exist_ok=True)
    frames, gt, det = render_sequence(config)
    quality = [cv2.IMWRITE_JPEG_QUALITY, config.jpeg_quality]
    info = config.sequence_info(image_dir)
    for frame, image in frames:
        ok, data = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), quality)
        if not ok:
            raise RuntimeError(f"OpenCV could not encode frame {frame} as JPEG")
        info.image_path(frame).write_bytes(data.tobytes())
    write_seqinfo(folder / "seqinfo.ini", info)
    write_gt(folder / "gt" / "gt.txt", gt)
    write_detections(folder / "det" / "det.txt", det)
    return folder


def _paste(image: np.ndarray, texture: np.ndarray, mask: np.ndarray, box: np.ndarray) -> None:
    H, W = image.shape[:2]
    x1, y1, x2, y2 = box
    cx1, cy1, cx2, cy2 = max(x1, 0), max(y1, 0), min(x2, W), min(y2, H)
    if cx2 > cx1 and cy2 > cy1:
        inside = (slice(cy1 - y1, cy2 - y1), slice(cx1 - x1, cx2 - x1))
        target = image[cy1:cy2, cx1:cx2]
        target[mask[inside]] = texture[inside][mask[inside]]


def pan_margin(config: SyntheticConfig) -> int:
    """Columns of background beyond each side of the view, for the camera to pan over."""
    return int(np.ceil(config.pan_amplitude))


def render_background(config: SyntheticConfig) -> np.ndarray:
    """(H, W + 2 pan margin, 3) uint8 static background: a smooth colour field with a fine
    fixed texture, wide enough for the camera's pan."""
    rng = stream_rng(config.seed, STREAM_BACKGROUND)
    width = config.width + 2 * pan_margin(config)
    coarse = rng.uniform(*BACKGROUND_LEVELS, (*BACKGROUND_GRID, 3)).astype(np.float32)
    grey = coarse.mean(axis=2, keepdims=True)
    coarse = grey + config.background_saturation * (coarse - grey)
    smooth = cv2.resize(coarse, (width, config.height), interpolation=cv2.INTER_CUBIC)
    grain = rng.normal(0, BACKGROUND_GRAIN_STD, (config.height, width, 1))
    grain = grain.astype(np.float32)
    return np.clip(smooth + grain, 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------- annotations


def ground_truth(objects: SyntheticObjects) -> BoxTable:
    """MOT16-style gt rows for every alive (frame, object), sorted by frame then id."""
    t, k = np.nonzero(objects.alive)
    n = len(t)
    return BoxTable(
        frame=t + 1,
        track_id=k + 1,
        box=objects.box[t, k].astype(np.float64),
        score=np.ones(n),
        cls=np.ones(n, np.int64),
        visibility=np.round(objects.visibility[t, k], 3),
    )


def detections(config: SyntheticConfig, objects: SyntheticObjects, gt: BoxTable) -> BoxTable:
    """Noisy detections of visible gt objects plus false positives (see SyntheticConfig)."""
    rng = stream_rng(config.seed, STREAM_DETECTIONS)
    W, H = config.width, config.height
    meet = objects.crossing_meet[gt.track_id - 1]
    near_meeting = (meet >= 0) & (np.abs(gt.frame - 1 - meet) <= config.crossing_window)
    miss_rate = np.where(near_meeting, config.crossing_miss_rate, config.miss_rate)
    detected = (gt.visibility >= config.det_min_visibility) & (rng.random(len(gt)) >= miss_rate)
    xywh = gt.xywh[detected]
    std = config.det_noise_std
    centre = xywh[:, :2] + xywh[:, 2:] / 2
    centre += rng.normal(0, std, centre.shape) * xywh[:, 2:]
    size = xywh[:, 2:] * np.exp(rng.normal(0, std, centre.shape))
    score = (
        TRUE_SCORE_BASE
        + TRUE_SCORE_PER_VISIBILITY * gt.visibility[detected]
        + rng.normal(0, TRUE_SCORE_STD, len(centre))
    )
    true_frames = gt.frame[detected]

    n_false = rng.poisson(config.fp_rate, config.n_frames)
    false_frames = np.repeat(np.arange(1, config.n_frames + 1), n_false)
    m = len(false_frames)
    false_h = rng.uniform(config.min_height, config.max_height, m) * H
    false_size = np.stack([false_h * rng.uniform(*FALSE_ASPECT_RANGE, m), false_h], axis=1)
    false_centre = rng.uniform(0, 1, (m, 2)) * [W, H]
    false_score = rng.uniform(*FALSE_SCORE_RANGE, m)

    centre = np.concatenate([centre, false_centre])
    size = np.concatenate([size, false_size])
    box = np.clip(np.concatenate([centre - size / 2, centre + size / 2], axis=1), 0, [W, H, W, H])
    # Round as the det.txt writer does, so rendered and re-read detections agree.
    left_top = np.round(box[:, :2], 2)
    width_height = np.round(np.round(box[:, 2:], 2) - left_top, 2)
    big_enough = (width_height >= MIN_DETECTION_PX).all(axis=1)
    frame = np.concatenate([true_frames, false_frames])
    score = np.round(np.clip(np.concatenate([score, false_score]), SCORE_FLOOR, 1.0), 3)
    order = np.lexsort((-score, frame))
    order = order[big_enough[order]]
    n = len(order)
    return BoxTable(
        frame=frame[order],
        track_id=np.full(n, -1),
        box=np.concatenate([left_top, left_top + width_height], axis=1)[order],
        score=score[order],
        cls=np.full(n, -1),
        visibility=np.ones(n),
    )
