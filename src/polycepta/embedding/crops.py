"""Boxes of one frame -> one normalised ``(n, 3, h, w)`` batch for the backbone.

Geometry: pixel ``i`` covers ``[i, i + 1)``; a box takes the pixels whose centres ``i + 0.5`` lie
inside it, after clipping to the image. So ``x1 = 9.6, x2 = 20.4`` takes columns 10..19.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

# torchvision's ImageNet statistics: the backbone's weights were trained on inputs normalised so.
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
_UINT8_MAX = 255.0


@dataclass(frozen=True)
class CropConfig:
    """How boxes become backbone inputs.

    Attributes:
        height, width: crop size in pixels. 256x128 keeps the 2:1 aspect of pedestrians (the
            common person re-identification input size).
        min_side: a box whose clipped width or height is below this many pixels gives no valid
            appearance: under 8 px the final 1/32-stride feature map would be empty of content.
        min_visible_fraction: a box with less than this fraction of its area inside the image
            gives no valid appearance: the crop then shows mostly which part happens to be in
            view rather than the object.
    """

    height: int = 256
    width: int = 128
    min_side: float = 8.0
    min_visible_fraction: float = 0.5

    def __post_init__(self) -> None:
        if self.height < 1 or self.width < 1:
            raise ValueError(f"crop size must be positive, got {self.height}x{self.width}")

    @property
    def size(self) -> tuple[int, int]:
        """(height, width)."""
        return (self.height, self.width)


DEFAULT_CROP = CropConfig()


def box_pixels(
    boxes: np.ndarray, image_shape: tuple[int, int], config: CropConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Integer pixel ranges of boxes clipped to an image, and which boxes give a valid crop.

    Args:
        boxes: (n, 4) x1, y1, x2, y2 in pixels (float; may lie partly or fully outside).
        image_shape: (H, W) of the image.
    Returns:
        pixels: (n, 4) int64 x0, y0, x1, y1, half-open column/row ranges inside the image.
        valid: (n,) bool, box is finite, non-degenerate, at least ``min_side`` px on each side
            after clipping and at least ``min_visible_fraction`` inside the image.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    height, width = image_shape
    finite = np.isfinite(boxes).all(axis=1)
    safe = np.where(finite[:, None], boxes, 0.0)
    limits = np.array([width, height, width, height], dtype=np.float64)
    clipped = np.clip(safe, 0.0, limits)
    # Round-half-up of the edges selects the pixels whose centres lie inside the box.
    pixels = np.floor(clipped + 0.5).astype(np.int64)

    clipped_w = clipped[:, 2] - clipped[:, 0]
    clipped_h = clipped[:, 3] - clipped[:, 1]
    area = (safe[:, 2] - safe[:, 0]) * (safe[:, 3] - safe[:, 1])
    nondegenerate = (safe[:, 2] > safe[:, 0]) & (safe[:, 3] > safe[:, 1])
    visible = np.divide(clipped_w * clipped_h, area, out=np.zeros_like(area), where=nondegenerate)
    has_pixels = (pixels[:, 2] > pixels[:, 0]) & (pixels[:, 3] > pixels[:, 1])
    valid = (
        finite
        & nondegenerate
        & has_pixels
        & (clipped_w >= config.min_side)
        & (clipped_h >= config.min_side)
        & (visible >= config.min_visible_fraction)
    )
    return pixels, valid


def _normalisation_constants() -> tuple[np.ndarray, np.ndarray]:
    """Per-channel (scale, offset), (3,) float32, with ``(x / 255 - mean) / std == x * scale -
    offset``; read-only."""
    mean = np.asarray(IMAGENET_MEAN, dtype=np.float64)
    std = np.asarray(IMAGENET_STD, dtype=np.float64)
    scale = (1.0 / (_UINT8_MAX * std)).astype(np.float32)
    offset = (mean / std).astype(np.float32)
    scale.setflags(write=False)
    offset.setflags(write=False)
    return scale, offset


_SCALE, _OFFSET = _normalisation_constants()


def normalise(crops: np.ndarray, channels_last: bool = False) -> torch.Tensor:
    """(n, h, w, 3) uint8 RGB -> (n, 3, h, w) float32 ImageNet-normalised tensor.

    numpy, not torch: on a few CPU cores it is several times faster here. Broadcasting over the
    innermost length-3 channel axis runs numpy's slow short inner loop, so the channels_last path
    tiles the constants over whole rows and the NCHW path writes channel planes.
    """
    n, h, w, _ = crops.shape
    if channels_last:
        rows = np.multiply(crops.reshape(n, h, w * 3), np.tile(_SCALE, w), dtype=np.float32)
        rows -= np.tile(_OFFSET, w)
        # (n, h, w, 3) viewed as (n, 3, h, w) is exactly the channels_last layout.
        return torch.from_numpy(rows.reshape(n, h, w, 3)).permute(0, 3, 1, 2)
    planes = np.empty((n, 3, h, w), dtype=np.float32)
    np.multiply(crops.transpose(0, 3, 1, 2), _SCALE[:, None, None], out=planes, dtype=np.float32)
    planes -= _OFFSET[:, None, None]
    return torch.from_numpy(planes)


def crop_pixels(
    image: np.ndarray, boxes: np.ndarray, config: CropConfig = DEFAULT_CROP
) -> tuple[np.ndarray, np.ndarray]:
    """Crop and resize every box of one frame: image (H, W, 3) uint8 RGB, boxes (n, 4) ->
    (crops (n, h, w, 3) uint8 RGB, zero where not valid; valid (n,) bool, see box_pixels)."""
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image must be (H, W, 3) uint8, got {image.shape} {image.dtype}")
    pixels, valid = box_pixels(boxes, image.shape[:2], config)
    crops = np.zeros((len(pixels), config.height, config.width, 3), dtype=np.uint8)
    size = (config.width, config.height)  # cv2 takes (width, height)
    # One resize per box is inherent (each box has its own scale); cv2 writes into the slot.
    for i in np.flatnonzero(valid):
        x0, y0, x1, y1 = pixels[i]
        cv2.resize(image[y0:y1, x0:x1], size, dst=crops[i], interpolation=cv2.INTER_LINEAR)
    return crops, valid


def crop_batch(
    image: np.ndarray,
    boxes: np.ndarray,
    config: CropConfig = DEFAULT_CROP,
    *,
    channels_last: bool = False,
) -> tuple[torch.Tensor, np.ndarray]:
    """Crop, resize and normalise every box of one frame into one batch.

    Args:
        image: (H, W, 3) uint8 RGB.
        boxes: (n, 4) x1, y1, x2, y2 in pixels.
        config: crop size and validity thresholds.
        channels_last: return a tensor in ``torch.channels_last`` memory format (free: the crops
            are built as (n, h, w, 3)); otherwise contiguous NCHW.
    Returns:
        batch: (n, 3, h, w) float32, ImageNet-normalised RGB; rows of invalid boxes are 0.
        valid: (n,) bool, see :func:`box_pixels`.
    """
    crops, valid = crop_pixels(image, boxes, config)
    batch = normalise(crops, channels_last)
    if not valid.all():
        batch[torch.from_numpy(~valid)] = 0.0
    return batch, valid
