"""The looks of synthetic objects, each drawn inside its box.

- blocks (:func:`block_looks`, :func:`object_texture`): the whole box in two colours in a
  stripe, checker or diagonal pattern, a "head" band of a third colour and a dark outline, so
  that an ImageNet CNN tells them apart;
- person figures (:func:`random_looks`, :func:`person_figure`): head, torso with arms, legs and
  shoes, each in its own colour, with the background showing around them.

A person re-identification backbone tells real people apart mostly by the colours of their
upper and lower clothing; the blocks all look alike to it (cosine ~0.6 between different
blocks against ~0.2 between different people of MOT16-09). The figures give it the cues it was
trained on (~0.45 between different figures, ~0.95 for one figure seen twice).
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np

# Patterns an object's texture can have (index = SyntheticObjects.pattern).
PATTERNS = ("horizontal stripes", "vertical stripes", "checker", "diagonal stripes")
HEAD_FRACTION = 0.18  # top part of an object drawn in its "head" colour (a person's head ~1/6)
OUTLINE_PX = 2  # dark outline so touching objects stay visually separate
# Looks: hue, saturation and value ranges of the main colour; the second colour is shifted in
# hue and darker so the pattern always shows; stripe period as a fraction of the height.
SECOND_HUE_SHIFT = (0.2, 0.4)
SATURATION_RANGE = (0.6, 1.0)
VALUE_RANGE = (0.55, 1.0)
SECOND_COLOUR_SCALE = (0.8, 0.6)  # saturation, value factors
HEAD_COLOUR_SV = (0.5, 0.9)  # pale heads, like faces and hair differ less than clothes
PERIOD_RANGE = (0.06, 0.15)
MIN_PERIOD_PX = 3
OUTLINE_GREY = 20
# Body layout as fractions of the box height (rows) and width (columns): a standing adult is
# about 7.5 heads tall, shoulders about 2 heads wide.
HEAD_ROWS = (0.01, 0.14)
HAIR_ROWS = (0.0, 0.06)
HEAD_HALF_WIDTH = 0.17
TORSO_ROWS = (0.14, 0.53)
TORSO_HALF_WIDTH = (0.36, 0.30)  # at the shoulders, at the waist
ARM_HALF_WIDTH = 0.5  # arms hang at the sides, out to the box edge
ARM_WIDTH = 0.13
ARM_ROWS = (0.16, 0.50)
LEG_ROWS = (0.53, 0.95)
LEG_HALF_WIDTH = (0.30, 0.26)  # outer edge of the legs at the hip, at the ankle
LEG_GAP = 0.05  # half the gap between the legs
SHOE_ROWS = (0.95, 1.0)
SHOE_GREY = 30
# Skin tones (RGB) and hair colours people have.
SKIN_TONES = ((241, 194, 167), (224, 172, 138), (198, 134, 100), (141, 85, 54), (92, 58, 40))
HAIR_COLOURS = ((20, 17, 15), (80, 50, 30), (150, 110, 60), (200, 180, 140), (120, 120, 120))
# Clothing: a share of plain dark, grey or white garments, as in street scenes; the rest
# coloured. Trousers are mostly dark.
NEUTRAL_SHARE = 0.3
NEUTRAL_VALUES = (0.12, 0.45, 0.92)
COLOUR_SATURATION = (0.5, 1.0)
COLOUR_VALUE = (0.45, 1.0)
TROUSER_VALUE = (0.12, 0.55)
STRIPED_SHARE = 0.3  # shirts with horizontal stripes of a second colour
STRIPE_PERIOD = 0.05  # of the box height


def block_looks(rng: np.random.Generator, count: int, partner: np.ndarray) -> list[tuple]:
    """Per object (body hue, second hue, head hue, saturation, value, pattern, period)."""
    hue = rng.random(count)
    pattern = rng.integers(len(PATTERNS), size=count)
    # The later member of a crossing pair takes the opposite hue and another pattern.
    for k in np.flatnonzero(partner > np.arange(count)):
        j = partner[k]
        hue[j] = (hue[k] + 0.5) % 1.0
        pattern[j] = (pattern[k] + rng.integers(1, len(PATTERNS))) % len(PATTERNS)
    second = (hue + rng.uniform(*SECOND_HUE_SHIFT, count)) % 1.0
    head = rng.random(count)
    saturation = rng.uniform(*SATURATION_RANGE, count)
    value = rng.uniform(*VALUE_RANGE, count)
    period = rng.uniform(*PERIOD_RANGE, count)
    return list(zip(hue, second, head, saturation, value, pattern, period, strict=True))


def _rgb_array(hue: float, saturation: float, value: float) -> np.ndarray:
    rgb = np.array(colorsys.hsv_to_rgb(hue, saturation, value))
    return np.round(rgb * 255).astype(np.uint8)


def object_texture(
    height: int,
    width: int,
    hue: float,
    second_hue: float,
    head_hue: float,
    saturation: float,
    value: float,
    pattern: int,
    period: float,
) -> np.ndarray:
    """(height, width, 3) uint8 RGB look of one object; ``period`` is a fraction of height."""
    step = max(MIN_PERIOD_PX, round(period * height))
    y, x = np.mgrid[:height, :width]
    if PATTERNS[pattern] == "horizontal stripes":
        mask = (y // step) % 2 == 0
    elif PATTERNS[pattern] == "vertical stripes":
        mask = (x // step) % 2 == 0
    elif PATTERNS[pattern] == "checker":
        mask = ((y // step) + (x // step)) % 2 == 0
    else:
        mask = ((x + y) // step) % 2 == 0
    first = _rgb_array(hue, saturation, value)
    scale_s, scale_v = SECOND_COLOUR_SCALE
    second = _rgb_array(second_hue, saturation * scale_s, value * scale_v)
    texture = np.where(mask[..., None], first, second)
    texture[: max(1, round(HEAD_FRACTION * height))] = _rgb_array(head_hue, *HEAD_COLOUR_SV)
    texture[:OUTLINE_PX] = texture[-OUTLINE_PX:] = OUTLINE_GREY
    texture[:, :OUTLINE_PX] = texture[:, -OUTLINE_PX:] = OUTLINE_GREY
    return texture.astype(np.uint8)


@dataclass(frozen=True)
class PersonLook:
    """Colours (RGB uint8 triples) and shirt pattern of one figure."""

    shirt: tuple[int, int, int]
    stripe: tuple[int, int, int] | None  # None: a plain shirt
    trousers: tuple[int, int, int]
    skin: tuple[int, int, int]
    hair: tuple[int, int, int]


def _rgb(hue: float, saturation: float, value: float) -> tuple[int, int, int]:
    r, g, b = colorsys.hsv_to_rgb(hue % 1.0, saturation, value)
    return round(r * 255), round(g * 255), round(b * 255)


def _garment(rng: np.random.Generator, hue: float, value_range=COLOUR_VALUE):
    if rng.random() < NEUTRAL_SHARE:
        return _rgb(0.0, 0.0, float(rng.choice(NEUTRAL_VALUES)))
    return _rgb(hue, rng.uniform(*COLOUR_SATURATION), rng.uniform(*value_range))


def random_looks(rng: np.random.Generator, count: int, partner: np.ndarray) -> list[PersonLook]:
    """``count`` looks; ``partner`` (count,) pairs objects (-1: none): the later member of a
    pair takes the opposite shirt hue and a coloured shirt, so the two always differ."""
    shirt_hue = rng.random(count)
    looks = []
    for k in range(count):
        j = partner[k]
        distinct = 0 <= j < k
        if distinct:
            shirt_hue[k] = shirt_hue[j] + 0.5
        shirt = (
            _rgb(shirt_hue[k], rng.uniform(*COLOUR_SATURATION), rng.uniform(*COLOUR_VALUE))
            if distinct
            else _garment(rng, shirt_hue[k])
        )
        stripe = _garment(rng, rng.random()) if rng.random() < STRIPED_SHARE else None
        trousers = _garment(rng, rng.random(), TROUSER_VALUE)
        skin = SKIN_TONES[rng.integers(len(SKIN_TONES))]
        hair = HAIR_COLOURS[rng.integers(len(HAIR_COLOURS))]
        looks.append(PersonLook(shirt, stripe, trousers, skin, hair))
    return looks


def person_figure(height: int, width: int, look: PersonLook) -> tuple[np.ndarray, np.ndarray]:
    """The figure filling a (height, width) box.

    Returns:
        texture: (height, width, 3) uint8 RGB (0 outside the figure).
        mask: (height, width) bool, the pixels the figure covers.
    """
    y, x = np.mgrid[:height, :width]
    v = (y + 0.5) / height  # 0 at the top of the box, 1 at the bottom
    u = np.abs((x + 0.5) / width - 0.5)  # 0 on the centre line, 0.5 at the sides
    texture = np.zeros((height, width, 3), np.uint8)
    mask = np.zeros((height, width), bool)

    def paint(region: np.ndarray, colour) -> None:
        texture[region] = colour
        mask[region] = True

    def rows(span) -> np.ndarray:
        return (v >= span[0]) & (v < span[1])

    head_centre, head_radius = sum(HEAD_ROWS) / 2, (HEAD_ROWS[1] - HEAD_ROWS[0]) / 2
    head = ((v - head_centre) / head_radius) ** 2 + (u / HEAD_HALF_WIDTH) ** 2 <= 1
    paint(head, look.skin)
    paint(head & rows(HAIR_ROWS), look.hair)

    arms = rows(ARM_ROWS) & (u <= ARM_HALF_WIDTH) & (u >= ARM_HALF_WIDTH - ARM_WIDTH)
    paint(arms, look.shirt)
    torso_t = (v - TORSO_ROWS[0]) / (TORSO_ROWS[1] - TORSO_ROWS[0])
    torso = rows(TORSO_ROWS) & (u <= np.interp(torso_t, [0, 1], TORSO_HALF_WIDTH))
    paint(torso, look.shirt)
    if look.stripe is not None:
        period = max(2, round(STRIPE_PERIOD * height))
        paint(torso & ((y // period) % 2 == 1), look.stripe)

    leg_t = (v - LEG_ROWS[0]) / (LEG_ROWS[1] - LEG_ROWS[0])
    legs = rows(LEG_ROWS) & (u >= LEG_GAP) & (u <= np.interp(leg_t, [0, 1], LEG_HALF_WIDTH))
    paint(legs, look.trousers)
    shoes = rows(SHOE_ROWS) & (u >= LEG_GAP) & (u <= LEG_HALF_WIDTH[1])
    paint(shoes, (SHOE_GREY,) * 3)
    return texture, mask
