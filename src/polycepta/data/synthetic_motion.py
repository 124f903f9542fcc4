"""Object motion for synthetic sequences: trajectories, sizes, looks and box visibility."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from polycepta.data.figures import block_looks, object_texture, person_figure, random_looks
from polycepta.data.synthetic_config import (
    STREAM_LOOK,
    STREAM_MOTION,
    SyntheticConfig,
    camera_offset,
    stream_rng,
)

OFF_SCREEN = -1e6  # a position no box near it meets the image
# Speed limits relative to the mean speed, so random acceleration never stalls or launches one.
MIN_SPEED_FACTOR, MAX_SPEED_FACTOR = 0.3, 2.0
ASPECT_LIMITS = (0.2, 0.8)  # keep sampled aspect ratios upright
MIN_OBJECT_WIDTH_PX = 4
# Crossing pairs meet in the central part of the image; their sizes differ by at most 5 %, their
# lanes by a few % of the height, and their positions wobble slightly from frame to frame.
CROSSING_X_RANGE = (0.3, 0.7)
CROSSING_Y_RANGE = (0.35, 0.65)
CROSSING_SIZE_SPREAD = 0.05
CROSSING_LANE_STD = 0.03
POSITION_JITTER_PX = 0.3
# Occluding crossings: the near walker is this much taller (nearer) than the far one, its box
# covers this share of the far one's height when they overlap (the far one stays detected:
# half its box shows, det_min_visibility is 0.35) and both walk at this share of the speed,
# so the far one's crops show the near one for several frames.
OCCLUDER_SCALE = 1.1
OCCLUDED_SHARE = 0.5
OCCLUDING_SPEED_FACTOR = 0.5
ENTRY_MIN_SPEED = 0.5  # entering objects move inwards at >= this x their speed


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
        occluding_meet: (K,) int64, 0-based frame where the near walker of an occluding
            crossing stands right in front of the far one (both members), -1 for the others.
    """

    box: np.ndarray
    alive: np.ndarray
    visibility: np.ndarray
    depth: np.ndarray
    textures: list[np.ndarray]
    crossing_meet: np.ndarray
    masks: list[np.ndarray]
    occluding_meet: np.ndarray | None = None


def simulate_objects(config: SyntheticConfig) -> SyntheticObjects:
    """Trajectories, sizes, textures and visibility of every object (see SyntheticObjects)."""
    rng = stream_rng(config.seed, STREAM_MOTION)
    T = config.n_frames
    free = _free_objects(config, rng)
    pairs = _crossing_pairs(config, rng)
    # Its own stream: the other objects move as they did before occluding crossings existed.
    cover = _occluding_pairs(config, stream_rng(config.seed, STREAM_MOTION, 1))
    groups = (free, pairs, cover)
    centre = np.concatenate([g["centre"] for g in groups], axis=1)  # (T, K, 2)
    centre[..., 0] -= camera_offset(config)[:, None]  # the world seen from a panning camera
    size = np.concatenate([g["size"] for g in groups])  # (K, 2) w, h
    born = np.concatenate([g["born"] for g in groups])  # (K,)
    unscripted, occluding = np.full(len(free["born"]), -1), np.full(len(cover["born"]), -1)
    meet = np.concatenate([unscripted, pairs["meet"], occluding])
    covered = np.concatenate([unscripted, np.full(len(pairs["born"]), -1), cover["meet"]])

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
    box, alive, size = box[:, order], alive[:, order], size[order]
    meet, covered = meet[order], covered[order]

    partner = np.maximum(_partners(meet), _partners(covered))  # a pair's looks differ
    textures, masks = _appearances(config, size, partner)
    # Taller objects are nearer; the tiny id term breaks ties deterministically.
    depth = size[:, 1] + 1e-6 * np.arange(len(order))
    visibility = box_visibility(box, alive, depth, config.width, config.height)
    return SyntheticObjects(box, alive, visibility, depth, textures, meet, masks, covered)


def _appearances(config: SyntheticConfig, size: np.ndarray, partner: np.ndarray):
    """(textures, masks) of K objects of (K, 2) sizes w, h (see SyntheticObjects)."""
    look_rng = stream_rng(config.seed, STREAM_LOOK)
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


def _occluding_pairs(config: SyntheticConfig, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Occluding crossings: pairs walking slowly past each other in opposite directions, the
    near one (2i + 1: taller, lower in the image) in front of the far one (2i) at frame
    ``meet``, placed half way between scripted crossings; neither turns back."""
    T, W, H, n = config.n_frames, config.width, config.height, config.occluding_crossings
    step = config.crossings / max(n, 1)
    slot = np.round(step * np.arange(n) + step / 2).astype(np.int64)
    meet = config.first_crossing + config.crossing_interval * slot + config.crossing_interval // 2
    far = _sizes(config, rng, n)
    size = np.stack([far, np.round(far * OCCLUDER_SCALE)], axis=1).reshape(2 * n, 2)
    meet_x = rng.uniform(*CROSSING_X_RANGE, n) * W
    far_y = rng.uniform(*CROSSING_Y_RANGE, n) * H
    # The near box's top edge OCCLUDED_SHARE of the far box's height above its bottom edge.
    near_top = far_y + far[:, 1] * (0.5 - OCCLUDED_SHARE)
    lane_y = np.stack([far_y, near_top + size[1::2, 1] / 2], axis=1).reshape(-1)
    speed = _speeds(config, rng, 2 * n) * OCCLUDING_SPEED_FACTOR
    direction = np.tile([1.0, -1.0], n)
    dt = np.arange(T)[:, None] - np.repeat(meet, 2)[None, :]  # (T, 2n)
    centre = np.empty((T, 2 * n, 2))
    centre[..., 0] = np.repeat(meet_x, 2) + dt * speed * direction
    centre[..., 1] = lane_y
    centre += rng.normal(0, POSITION_JITTER_PX, (T, 2 * n, 2))
    return {"centre": centre, "size": size, "born": np.zeros(2 * n, np.int64),
            "meet": np.repeat(meet, 2)}  # fmt: skip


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
