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
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from polycepta.data.figures import block_looks, object_texture, person_figure, random_looks
from polycepta.io.mot import write_detections, write_gt, write_seqinfo
from polycepta.structures import BoxTable, InputError, SequenceInfo

FIGURES = ("block", "person")
OFF_SCREEN = -1e6  # a position no box near it meets the image
MIN_DETECTION_PX = 2.0  # detections smaller than this after clipping are dropped
# Speed limits relative to the mean speed, so random acceleration never stalls or launches one.
MIN_SPEED_FACTOR, MAX_SPEED_FACTOR = 0.3, 2.0
ASPECT_LIMITS = (0.2, 0.8)  # keep sampled aspect ratios upright
MIN_OBJECT_WIDTH_PX = 4
# Background: a coarse random colour grid blown up to a smooth field, plus fixed grain.
BACKGROUND_GRID = (6, 8)  # rows, columns
BACKGROUND_LEVELS = (70, 180)  # mid-range grey levels, so objects stand out in any colour
BACKGROUND_GRAIN_STD = 8.0
# Crossing pairs meet in the central part of the image; their sizes differ by at most 5 %, their
# lanes by a few % of the height, and their positions wobble slightly from frame to frame.
CROSSING_X_RANGE = (0.3, 0.7)
CROSSING_Y_RANGE = (0.35, 0.65)
CROSSING_SIZE_SPREAD = 0.05
CROSSING_LANE_STD = 0.03
POSITION_JITTER_PX = 0.3
ENTRY_MIN_SPEED = 0.5  # entering objects move inwards at >= this x their speed
# Detection scores: true detections score higher the more visible they are, false positives
# lower, with overlap, as a real detector's do.
TRUE_SCORE_BASE, TRUE_SCORE_PER_VISIBILITY, TRUE_SCORE_STD = 0.5, 0.45, 0.08
FALSE_SCORE_RANGE = (0.05, 0.55)
FALSE_ASPECT_RANGE = (0.3, 0.6)
SCORE_FLOOR = 0.05
# Seed-sequence streams, so that e.g. changing detection noise leaves trajectories unchanged.
_STREAM_MOTION, _STREAM_LOOK, _STREAM_DETECTIONS, _STREAM_PIXELS, _STREAM_BACKGROUND = range(5)


@dataclass(frozen=True)
class SyntheticConfig:
    """What to render. Sizes are fractions of the image height; speeds px per frame."""

    name: str = "SYN-01"
    n_frames: int = 100
    width: int = 640
    height: int = 480
    frame_rate: float = 25.0
    seed: int = 0
    # objects
    n_objects: int = 6  # objects inside the image at frame 1
    enter_rate: float = 0.05  # mean number of new objects entering through a border per frame
    leave_rate: float = 0.005  # per object and frame: chance it turns towards the nearest border
    speed: float = 3.0  # mean speed
    speed_std: float = 1.0
    accel_std: float = 0.1  # random acceleration per axis, px / frame^2
    vertical_ratio: float = 0.3  # vertical / horizontal speed: people cross the view sideways
    min_height: float = 0.18  # object height range
    max_height: float = 0.4
    aspect: float = 0.4  # width / height, pedestrian-like
    aspect_std: float = 0.03
    # detections
    det_noise_std: float = 0.04  # centre jitter (fraction of width/height) and log-size jitter
    miss_rate: float = 0.1  # chance a visible object is not detected
    fp_rate: float = 0.3  # mean false positives per frame
    det_min_visibility: float = 0.35  # objects less visible than this are never detected
    # scripted crossings
    crossings: int = 0  # number of crossing pairs
    crossing_interval: int = 25  # frames between successive meeting points
    first_crossing: int = 40  # frame index (0-based) of the first meeting point
    bounce_prob: float = 0.5  # chance a pair turns back at the meeting point instead of passing
    crossing_miss_rate: float = 0.6  # detection miss chance close to the meeting point
    crossing_window: int = 3  # frames on each side of the meeting point with that miss rate
    # rendering
    figure: str = "block"  # "block": striped rectangles; "person": figures (data/figures.py)
    background_saturation: float = 1.0  # 0: grey like pavement, 1: full random colours
    pixel_noise_std: float = 3.0  # per-frame sensor noise, grey levels
    jpeg_quality: int = 90

    def __post_init__(self) -> None:
        positive = ("n_frames", "width", "height", "frame_rate", "speed", "aspect")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"SyntheticConfig.{name} must be > 0")
        if not 0 < self.min_height <= self.max_height < 1:
            raise ValueError("SyntheticConfig needs 0 < min_height <= max_height < 1")
        unit = ("miss_rate", "bounce_prob", "crossing_miss_rate", "det_min_visibility")
        for name in (*unit, "background_saturation"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"SyntheticConfig.{name} must lie in [0, 1]")
        if min(self.n_objects, self.crossings, self.enter_rate, self.fp_rate) < 0:
            raise ValueError("SyntheticConfig counts and rates must be >= 0")
        if self.figure not in FIGURES:
            raise ValueError(f"SyntheticConfig.figure must be one of {', '.join(FIGURES)}")

    def sequence_info(self, image_dir: Path | None = None) -> SequenceInfo:
        return SequenceInfo(
            name=self.name,
            frame_rate=self.frame_rate,
            length=self.n_frames,
            width=self.width,
            height=self.height,
            image_dir=image_dir,
            image_ext=".jpg",
        )


def crossing_scenario(seed: int = 0) -> SyntheticConfig:
    """Many motion-ambiguous crossings of pairs that look clearly different (see module doc):
    12 pairs over 300 frames, half of them bouncing, detections mostly missed at the meeting."""
    return SyntheticConfig(
        name=f"SYN-CROSS-{seed}",
        n_frames=300,
        seed=seed,
        n_objects=2,
        enter_rate=0.01,
        speed=6.0,
        speed_std=0.5,
        accel_std=0.03,
        miss_rate=0.05,
        fp_rate=0.2,
        crossings=12,
        crossing_interval=20,
        first_crossing=50,
        bounce_prob=0.5,
        crossing_miss_rate=0.7,
        crossing_window=3,
    )


@dataclass
class SyntheticObjects:
    """Every object of a sequence (K objects, T frames), ordered by id (= index + 1).

    Attributes:
        box: (T, K, 4) int64 x1, y1, x2, y2 pixel box of each object in each frame.
        alive: (T, K) bool, the object is in the sequence and its box meets the image.
        visibility: (T, K) float64, visible pixels / box area (0 where not alive).
        depth: (K,) float64, drawing order: larger is nearer, drawn later.
        textures: K arrays (h_k, w_k, 3) uint8 RGB.
        masks: K arrays (h_k, w_k) bool, the pixels of the box the object covers (all of them
            for blocks; person figures leave the background showing around them).
        crossing_meet: (K,) int64, 0-based meeting frame of a scripted pair, -1 for the others.
    """

    box: np.ndarray
    alive: np.ndarray
    visibility: np.ndarray
    depth: np.ndarray
    textures: list[np.ndarray]
    crossing_meet: np.ndarray
    masks: list[np.ndarray]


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

    def __len__(self) -> int:
        return self.config.n_frames

    def __iter__(self) -> Iterator[tuple[int, np.ndarray]]:
        for frame in range(1, self.config.n_frames + 1):
            yield frame, self.render(frame)

    def render(self, frame: int) -> np.ndarray:
        """The (H, W, 3) uint8 RGB image of one 1-based frame."""
        t = frame - 1
        image = self.background.copy()
        alive = self.objects.alive[t]
        for k in self._draw_order[alive[self._draw_order]]:
            _paste(image, self.objects.textures[k], self.objects.masks[k], self.objects.box[t, k])
        # Uniform integer noise with the configured std: a Gaussian draw costs 6x more.
        half_range = round(self.config.pixel_noise_std * np.sqrt(3))
        if half_range > 0:
            rng = _rng(self.config.seed, _STREAM_PIXELS, frame)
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


# --------------------------------------------------------------------------- simulation


def _rng(seed: int, stream: int, *more: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, stream, *more]))


def simulate_objects(config: SyntheticConfig) -> SyntheticObjects:
    """Trajectories, sizes, textures and visibility of every object (see SyntheticObjects)."""
    rng = _rng(config.seed, _STREAM_MOTION)
    T = config.n_frames
    free = _free_objects(config, rng)
    pairs = _crossing_pairs(config, rng)
    centre = np.concatenate([free["centre"], pairs["centre"]], axis=1)  # (T, K, 2)
    size = np.concatenate([free["size"], pairs["size"]])  # (K, 2) w, h
    born = np.concatenate([free["born"], pairs["born"]])  # (K,)
    meet = np.concatenate([np.full(len(free["born"]), -1), pairs["meet"]])

    top_left = np.round(centre - size / 2).astype(np.int64)
    box = np.concatenate([top_left, top_left + size.astype(np.int64)], axis=2)  # (T, K, 4)
    meets_image = (
        (box[..., 2] > 0)
        & (box[..., 0] < config.width)
        & (box[..., 3] > 0)
        & (box[..., 1] < config.height)
    )
    started = np.arange(T)[:, None] >= born[None, :]
    # Once an object has been in view and left, it stays gone, even if it would come back.
    seen = np.logical_or.accumulate(started & meets_image, axis=0)
    gone = np.logical_or.accumulate(seen & ~meets_image, axis=0)
    alive = started & meets_image & ~gone

    # Ids in order of first appearance; objects that never show up are dropped.
    first_seen = np.where(alive.any(axis=0), alive.argmax(axis=0), T)
    order = np.lexsort((np.arange(len(born)), first_seen))
    order = order[first_seen[order] < T]
    box, alive, size, meet = box[:, order], alive[:, order], size[order], meet[order]

    textures, masks = _appearances(config, size, _partners(meet))
    # Taller objects are nearer; the tiny id term breaks ties deterministically.
    depth = size[:, 1] + 1e-6 * np.arange(len(order))
    visibility = box_visibility(box, alive, depth, config.width, config.height)
    return SyntheticObjects(box, alive, visibility, depth, textures, meet, masks)


def _appearances(config: SyntheticConfig, size: np.ndarray, partner: np.ndarray):
    """(textures, masks) of K objects of (K, 2) sizes w, h (see SyntheticObjects)."""
    look_rng = _rng(config.seed, _STREAM_LOOK)
    if config.figure == "person":
        looks = random_looks(look_rng, len(size), partner)
        pairs = zip(size, looks, strict=True)
        drawn = [person_figure(int(h), int(w), look) for (w, h), look in pairs]
        return [t for t, _ in drawn], [m for _, m in drawn]
    looks = block_looks(look_rng, len(size), partner=partner)
    textures = [
        object_texture(int(h), int(w), *look) for (w, h), look in zip(size, looks, strict=True)
    ]
    return textures, [np.ones(t.shape[:2], bool) for t in textures]


def _sizes(config: SyntheticConfig, rng: np.random.Generator, count: int) -> np.ndarray:
    """(count, 2) integer-valued w, h."""
    height = rng.uniform(config.min_height, config.max_height, count) * config.height
    aspect = np.clip(rng.normal(config.aspect, config.aspect_std, count), *ASPECT_LIMITS)
    width = np.maximum(np.round(height * aspect), MIN_OBJECT_WIDTH_PX)
    return np.stack([width, np.round(height)], axis=1)


def _speeds(config: SyntheticConfig, rng: np.random.Generator, count: int) -> np.ndarray:
    low, high = MIN_SPEED_FACTOR * config.speed, MAX_SPEED_FACTOR * config.speed
    return np.clip(rng.normal(config.speed, config.speed_std, count), low, high)


def _free_objects(config: SyntheticConfig, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Randomly moving objects: n_objects inside at frame 0 plus Poisson entries per frame."""
    T, W, H = config.n_frames, config.width, config.height
    entries = rng.poisson(config.enter_rate, T)
    entries[0] = 0
    born = np.concatenate([np.zeros(config.n_objects, np.int64), np.repeat(np.arange(T), entries)])
    K = len(born)
    size = _sizes(config, rng, K)
    speed = _speeds(config, rng, K)
    heading = rng.uniform(0, 2 * np.pi, K)
    velocity = speed[:, None] * np.stack(
        [np.cos(heading), config.vertical_ratio * np.sin(heading)], axis=1
    )
    position = rng.uniform(size / 2, [W, H] - size / 2)  # (K, 2) inside the image

    # Entering objects start with their box one step inside a border, moving inwards.
    entering = np.flatnonzero(born > 0)
    side = rng.choice(4, K, p=_border_weights(config.vertical_ratio))[entering]
    axis = side // 2  # left, right -> x; top, bottom -> y
    inwards = np.where(side % 2 == 0, 1.0, -1.0)
    step = np.maximum(np.abs(velocity[entering, axis]), ENTRY_MIN_SPEED * speed[entering])
    velocity[entering, axis] = inwards * step
    half = size[entering, axis] / 2
    extent = np.array([W, H])[axis]
    position[entering, axis] = np.where(inwards > 0, step - half, extent - step + half)

    centre = np.full((T, K, 2), OFF_SCREEN)  # where an object is before it is born
    low, high = MIN_SPEED_FACTOR * config.speed, MAX_SPEED_FACTOR * config.speed
    for t in range(T):
        active = born <= t
        centre[t, active] = position[active]
        turn = active & (rng.random(K) < config.leave_rate)
        velocity[turn] = _towards_nearest_border(position[turn], velocity[turn], W, H)
        velocity += rng.normal(0, config.accel_std, (K, 2)) * active[:, None]
        norm = np.linalg.norm(velocity, axis=1, keepdims=True)
        velocity *= np.clip(norm, low, high) / np.maximum(norm, 1e-9)
        position = position + velocity * active[:, None]
    return {"centre": centre, "size": size, "born": born}


def _border_weights(vertical_ratio: float) -> np.ndarray:
    weights = np.array([1.0, 1.0, vertical_ratio, vertical_ratio])
    return weights / weights.sum()


def _towards_nearest_border(position: np.ndarray, velocity: np.ndarray, W: int, H: int):
    """(n, 2) velocities of the same speed pointing at the nearest border of each position."""
    distance = np.stack([position[:, 0], W - position[:, 0], position[:, 1], H - position[:, 1]])
    nearest = distance.argmin(axis=0)
    directions = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
    return directions[nearest] * np.linalg.norm(velocity, axis=1, keepdims=True)


def _crossing_pairs(config: SyntheticConfig, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Scripted pairs walking towards each other on one line, meeting at frame ``meet``.

    Object 2i comes from the left, 2i+1 from the right; they pass or (with bounce_prob) turn
    back at the meeting point.
    """
    T, W, H, n = config.n_frames, config.width, config.height, config.crossings
    meet = config.first_crossing + config.crossing_interval * np.arange(n)
    meet_x = rng.uniform(*CROSSING_X_RANGE, n) * W
    meet_y = rng.uniform(*CROSSING_Y_RANGE, n) * H
    size = np.repeat(_sizes(config, rng, n), 2, axis=0)
    # Nearly equal sizes, so box overlap cannot tell the two apart at the meeting point.
    spread = rng.uniform(1 - CROSSING_SIZE_SPREAD, 1 + CROSSING_SIZE_SPREAD, (2 * n, 1))
    size = np.round(size * spread)
    speed = _speeds(config, rng, 2 * n)
    bounce = np.repeat(rng.random(n) < config.bounce_prob, 2)
    direction = np.tile([1.0, -1.0], n)  # +x for the left walker, -x for the right one
    lane_offset = rng.normal(0, CROSSING_LANE_STD, 2 * n) * size[:, 1]
    jitter = rng.normal(0, POSITION_JITTER_PX, (T, 2 * n, 2))

    pair_meet = np.repeat(meet, 2)
    dt = np.arange(T)[:, None] - pair_meet[None, :]  # (T, 2n) frames since the meeting
    after = np.where(bounce, -1.0, 1.0)
    travelled = np.where(dt < 0, dt, dt * after) * speed * direction  # signed x displacement
    centre = np.empty((T, 2 * n, 2))
    centre[..., 0] = np.repeat(meet_x, 2) + travelled
    centre[..., 1] = np.repeat(meet_y, 2) + lane_offset
    centre += jitter
    # They exist from frame 0, so each shows up when its path first reaches the image.
    born = np.zeros(2 * n, np.int64)
    return {"centre": centre, "size": size, "born": born, "meet": pair_meet}


def _partners(meet: np.ndarray) -> np.ndarray:
    """(K,) index of each object's crossing partner, -1 for free objects."""
    partner = np.full(len(meet), -1)
    for value in np.unique(meet[meet >= 0]):
        members = np.flatnonzero(meet == value)
        if len(members) == 2:
            partner[members] = members[::-1]
    return partner


def box_visibility(
    box: np.ndarray, alive: np.ndarray, depth: np.ndarray, width: int, height: int
) -> np.ndarray:
    """Visible fraction of each box: pixels inside the image not covered by a nearer box,
    divided by the box area; found by painting object indices far to near into a label image.

    Args:
        box: (T, K, 4) int x1, y1, x2, y2.
        alive: (T, K) bool, which boxes exist in each frame.
        depth: (K,) larger is nearer.
    Returns:
        (T, K) float64 in [0, 1], 0 where not alive.
    """
    T, K = alive.shape
    order = np.argsort(depth, kind="stable")
    area = ((box[..., 2] - box[..., 0]) * (box[..., 3] - box[..., 1])).astype(np.float64)
    clipped = np.clip(box, 0, [width, height, width, height])
    visible = np.zeros((T, K))
    label = np.empty((height, width), np.int32)
    for t in range(T):
        drawn = order[alive[t, order]]
        label.fill(-1)
        for k in drawn:
            x1, y1, x2, y2 = clipped[t, k]
            label[y1:y2, x1:x2] = k
        # Counting inside each box touches far fewer pixels than a bincount of the image.
        for k in drawn:
            x1, y1, x2, y2 = clipped[t, k]
            visible[t, k] = np.count_nonzero(label[y1:y2, x1:x2] == k)
    return np.divide(visible, area, out=np.zeros((T, K)), where=alive)


def _paste(image: np.ndarray, texture: np.ndarray, mask: np.ndarray, box: np.ndarray) -> None:
    H, W = image.shape[:2]
    x1, y1, x2, y2 = box
    cx1, cy1, cx2, cy2 = max(x1, 0), max(y1, 0), min(x2, W), min(y2, H)
    if cx2 > cx1 and cy2 > cy1:
        inside = (slice(cy1 - y1, cy2 - y1), slice(cx1 - x1, cx2 - x1))
        target = image[cy1:cy2, cx1:cx2]
        target[mask[inside]] = texture[inside][mask[inside]]


def render_background(config: SyntheticConfig) -> np.ndarray:
    """(H, W, 3) uint8 static background: a smooth colour field with a fine fixed texture."""
    rng = _rng(config.seed, _STREAM_BACKGROUND)
    coarse = rng.uniform(*BACKGROUND_LEVELS, (*BACKGROUND_GRID, 3)).astype(np.float32)
    grey = coarse.mean(axis=2, keepdims=True)
    coarse = grey + config.background_saturation * (coarse - grey)
    smooth = cv2.resize(coarse, (config.width, config.height), interpolation=cv2.INTER_CUBIC)
    grain = rng.normal(0, BACKGROUND_GRAIN_STD, (config.height, config.width, 1))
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
    rng = _rng(config.seed, _STREAM_DETECTIONS)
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
