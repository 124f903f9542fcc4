"""What a synthetic sequence contains: its settings, ready-made scenarios and seed streams."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from polycepta.structures import SequenceInfo

FIGURES = ("block", "person")
# Seed-sequence streams, so that e.g. changing detection noise leaves trajectories unchanged.
STREAM_MOTION, STREAM_LOOK, STREAM_DETECTIONS, STREAM_PIXELS, STREAM_BACKGROUND = range(5)


def stream_rng(seed: int, stream: int, *more: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, stream, *more]))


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
    # occluding crossings: pairs where one walks right in front of the other, which stays
    # detected with its crops half covered (between the scripted crossings)
    occluding_crossings: int = 0
    # rendering
    figure: str = "block"  # "block": striped rectangles; "person": figures (data/figures.py)
    background_saturation: float = 1.0  # 0: grey like pavement, 1: full random colours
    pixel_noise_std: float = 3.0  # per-frame sensor noise, grey levels
    jpeg_quality: int = 90
    # camera: a pan back and forth, the view's left edge at A sin(2 pi t / period) px
    pan_amplitude: float = 0.0
    pan_period: float = 100.0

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
        if (
            min(
                self.n_objects,
                self.crossings,
                self.occluding_crossings,
                self.enter_rate,
                self.fp_rate,
            )
            < 0
        ):
            raise ValueError("SyntheticConfig counts and rates must be >= 0")
        if not (self.pan_amplitude >= 0 and self.pan_period > 0):
            raise ValueError("SyntheticConfig needs pan_amplitude >= 0 and pan_period > 0")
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


def camera_offset(config: SyntheticConfig) -> np.ndarray:
    """(T,) int64: how far right of its rest position the camera looks in each 0-based frame,
    in pixels; the scene moves left in the image by as much (the ground truth of camera-motion
    compensation: frame t to t + 1 is a shift of ``offset[t] - offset[t + 1]``)."""
    t = np.arange(config.n_frames)
    return np.round(config.pan_amplitude * np.sin(2 * np.pi * t / config.pan_period)).astype(
        np.int64
    )


def panning_scenario(seed: int = 0) -> SyntheticConfig:
    """People walking past a camera that pans back and forth 120 px each way every 4 s at
    25 fps (up to 7.5 px a frame, about a walker's speed): motion in image space alone
    mispredicts every box by the camera's motion."""
    return SyntheticConfig(
        name=f"SYN-PAN-{seed}",
        n_frames=200,
        seed=seed,
        n_objects=8,
        enter_rate=0.05,
        figure="person",
        miss_rate=0.2,
        pan_amplitude=120.0,
        pan_period=100.0,
    )


def crossing_scenario(seed: int = 0) -> SyntheticConfig:
    """Many motion-ambiguous crossings of pairs that look clearly different (see
    :mod:`polycepta.data.synthetic`): 12 pairs over 300 frames, half of them bouncing,
    detections mostly missed at the meeting."""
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
