"""Crop geometry, validity and normalisation on hand-made images."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from polycepta.embedding.crops import IMAGENET_MEAN, IMAGENET_STD, CropConfig, crop_batch

RED, GREEN, BLUE, WHITE = (255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 255)
H, W = 40, 80  # quadrants are 20 x 40


def quadrant_image() -> np.ndarray:
    image = np.zeros((H, W, 3), np.uint8)
    image[:20, :40] = RED
    image[:20, 40:] = GREEN
    image[20:, :40] = BLUE
    image[20:, 40:] = WHITE
    return image


def normalised(rgb: tuple[int, int, int]) -> np.ndarray:
    """By hand: (v / 255 - mean) / std per channel."""
    return np.array(
        [(v / 255 - m) / s for v, m, s in zip(rgb, IMAGENET_MEAN, IMAGENET_STD, strict=True)]
    )


def assert_colour(crop: torch.Tensor, rgb: tuple[int, int, int]) -> None:
    """crop: (3, h, w) normalised; every pixel must have the colour."""
    expected = torch.tensor(normalised(rgb), dtype=torch.float32).view(3, 1, 1)
    torch.testing.assert_close(crop, expected.expand_as(crop), atol=1e-5, rtol=0)


def test_normalised_values_by_hand():
    assert np.allclose(normalised(RED), [2.248908, -2.035714, -1.804444], atol=1e-6)
    image = np.full((10, 10, 3), 128, np.uint8)
    batch, valid = crop_batch(image, np.array([[0, 0, 10, 10]]), CropConfig(16, 8, min_side=1))
    expected = [
        (128 / 255 - 0.485) / 0.229,
        (128 / 255 - 0.456) / 0.224,
        (128 / 255 - 0.406) / 0.225,
    ]
    assert valid.tolist() == [True]
    assert batch.dtype == torch.float32 and batch.shape == (1, 3, 16, 8)
    for c in range(3):
        assert torch.allclose(batch[0, c], torch.tensor(expected[c]), atol=1e-6)


def test_box_on_each_quadrant_gives_its_colour():
    boxes = np.array([[0, 0, 40, 20], [40, 0, 80, 20], [0, 20, 40, 40], [40, 20, 80, 40]], float)
    batch, valid = crop_batch(quadrant_image(), boxes, CropConfig(32, 16))
    assert valid.all()
    for crop, colour in zip(batch, (RED, GREEN, BLUE, WHITE), strict=True):
        assert_colour(crop, colour)


def test_axes_not_swapped():
    # The top half: red on the left, green on the right; the bottom row of the crop stays red/green.
    batch, _ = crop_batch(quadrant_image(), np.array([[0, 0, 80, 20]]), CropConfig(8, 16))
    assert_colour(batch[0, :, :, :7], RED)
    assert_colour(batch[0, :, :, 9:], GREEN)


def test_box_half_outside_is_clipped():
    config = CropConfig(32, 16)
    # Half of the box lies left of the image: the crop is the red quadrant alone.
    batch, valid = crop_batch(quadrant_image(), np.array([[-40.0, 0, 40, 20]]), config)
    assert valid.tolist() == [True]  # visible fraction 0.5 == threshold
    assert_colour(batch[0], RED)
    # Less than half inside: not a valid appearance, and its row is zeros.
    batch, valid = crop_batch(quadrant_image(), np.array([[-50.0, 0, 40, 20]]), config)
    assert valid.tolist() == [False]
    assert batch.abs().max() == 0


def test_subpixel_box_takes_pixels_whose_centres_are_inside():
    image = np.zeros((10, 40, 3), np.uint8)
    image[:, :, 0] = np.arange(40, dtype=np.uint8)  # red channel = column index
    config = CropConfig(height=10, width=10, min_side=1)
    boxes = np.array([[9.6, 0.0, 20.4, 10.0], [9.4, 0.0, 19.4, 10.0]])
    batch, valid = crop_batch(image, boxes, config)
    assert valid.all()
    red = batch[:, 0] * IMAGENET_STD[0] + IMAGENET_MEAN[0]  # back to [0, 1]
    columns = torch.round(red * 255)  # (2, 10, 10); a 10 px wide crop of 10 columns is exact
    assert columns[0, 0].tolist() == list(range(10, 20))  # centres 10.5 .. 19.5
    assert columns[1, 0].tolist() == list(range(9, 19))  # centres 9.5 .. 18.5


@pytest.mark.parametrize(
    "box",
    [
        [100, 0, 140, 20],  # fully right of the image
        [-30, -30, -10, -10],  # fully above-left
        [10, 10, 10, 30],  # zero width
        [30, 10, 10, 30],  # x2 < x1
        [np.nan, 0, 20, 20],
        [0, 0, 7.9, 30],  # narrower than min_side (8)
    ],
)
def test_invalid_boxes_give_zero_rows(box):
    boxes = np.array([[0, 0, 40, 20], box], float)
    batch, valid = crop_batch(quadrant_image(), boxes, CropConfig(32, 16))
    assert valid.tolist() == [True, False]
    assert batch.shape == (2, 3, 32, 16)
    assert batch[1].abs().max() == 0
    assert_colour(batch[0], RED)


def test_no_boxes():
    batch, valid = crop_batch(quadrant_image(), np.zeros((0, 4)), CropConfig(32, 16))
    assert batch.shape == (0, 3, 32, 16) and valid.shape == (0,)


def test_channels_last_equals_contiguous():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (60, 90, 3), dtype=np.uint8)
    boxes = np.array([[3.2, 4.7, 50.1, 58.3], [10, 10, 30, 40], [-5, 20, 40, 70]])
    config = CropConfig(24, 12)
    plain, valid_plain = crop_batch(image, boxes, config)
    last, valid_last = crop_batch(image, boxes, config, channels_last=True)
    assert plain.is_contiguous()
    assert last.is_contiguous(memory_format=torch.channels_last)
    assert torch.equal(plain, last)
    assert np.array_equal(valid_plain, valid_last)


def test_rejects_non_uint8_rgb():
    with pytest.raises(ValueError, match="uint8"):
        crop_batch(np.zeros((10, 10, 3), np.float32), np.zeros((0, 4)))
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        crop_batch(np.zeros((10, 10), np.uint8), np.zeros((0, 4)))


coordinate = st.floats(-60, 140, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(coordinate, coordinate, coordinate, coordinate), max_size=6))
def test_validity_matches_the_rule(raw_boxes):
    boxes = np.array(raw_boxes, float).reshape(-1, 4)
    config = CropConfig(16, 8)
    batch, valid = crop_batch(quadrant_image(), boxes, config)
    assert batch.shape == (len(boxes), 3, 16, 8)
    for box, ok, crop in zip(boxes, valid, batch, strict=True):
        x1, y1, x2, y2 = box
        cw = min(x2, W) - max(x1, 0)
        ch = min(y2, H) - max(y1, 0)
        area = (x2 - x1) * (y2 - y1)
        expected = x2 > x1 and y2 > y1 and cw >= 8 and ch >= 8 and cw * ch / area >= 0.5
        assert ok == expected
        if not ok:
            assert crop.abs().max() == 0
