"""KITTI tracking files: ``label_02/NNNN.txt`` and ``image_02/NNNN/NNNNNN.png``.

A label line (space separated, 17 fields; tracker output adds an 18th, the score)::

    frame track_id type truncated occluded alpha left top right bottom h w l x y z rotation_y

Conventions here:
    * KITTI frames are 0-based; ours are 1-based: ``frame = kitti_frame + 1``. The image of our
      frame f is ``image_02/NNNN/{f - 1:06d}.png`` (``SequenceInfo.image_start = 0``).
    * ``cls`` uses the class ids of TrackEval's KITTI 2D box evaluation (:data:`KITTI_CLASSES`),
      so in a KITTI :class:`Sequence` (``source_format == "kitti"``) ``cls`` is not a
      MOTChallenge class. ``Person`` (the spelling in the tracking labels) and
      ``Person_sitting`` (the devkit readme's) are the same class.
    * DontCare rows are kept: track_id -1, score 0, cls 9. They are the regions KITTI asks
      evaluation to ignore (:func:`kitti_ignore_mask`).
    * As in the KITTI devkit, Van is a distractor of Car and Person_sitting one of Pedestrian
      (:data:`KITTI_DISTRACTORS`): matches to them are neither true nor false positives. Truck,
      Tram and Misc are ordinary other classes: a Car tracker's box on a Truck is a false
      positive.
    * ``score``: the 18th field when present, else 1 (0 for DontCare): the "consider" flag.
    * ``visibility``: from the occlusion level, see :data:`KITTI_OCCLUSION_VISIBILITY`. The raw
      truncation and occlusion levels (which the devkit uses to ignore objects) are in
      :class:`KittiLabels`.
    * Box ``right > left`` and ``bottom > top`` (zero size is an error, as for MOT gt); boxes are
      clipped to the image when the sequence is known, as for MOTChallenge files.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from polycepta.io.frames import read_image
from polycepta.io.mot import clip_boxes, warn_outside
from polycepta.io.rows import (
    check_frame_range,
    check_integer,
    check_unique_ids,
    first_bad_row,
    parse_rows,
    read_text,
)
from polycepta.structures import BoxTable, InputError, Sequence, SequenceInfo

# Class ids as in TrackEval's Kitti2DBox dataset (trackeval/datasets/kitti_2d_box.py).
KITTI_CLASSES = {
    "Car": 1,
    "Van": 2,
    "Truck": 3,
    "Pedestrian": 4,
    "Person_sitting": 5,
    "Cyclist": 6,
    "Tram": 7,
    "Misc": 8,
    "DontCare": 9,
}
# The tracking labels write sitting persons as "Person"; the devkit readme says Person_sitting.
KITTI_CLASS_ALIASES = {"Person": "Person_sitting"}
DONT_CARE = KITTI_CLASSES["DontCare"]
# Neighbouring classes the devkit does not count for or against a class (evaluate_tracking.py).
KITTI_DISTRACTORS = {
    KITTI_CLASSES["Car"]: (KITTI_CLASSES["Van"],),
    KITTI_CLASSES["Pedestrian"]: (KITTI_CLASSES["Person_sitting"],),
}
# KITTI's occlusion levels are qualitative (0 fully visible, 1 partly occluded, 2 largely
# occluded, 3 unknown); these are rough visible fractions for each, only an ordering really.
# "Unknown" counts as visible, as when a file gives no visibility at all.
KITTI_OCCLUSION_VISIBILITY = (1.0, 0.5, 0.25, 1.0)
KITTI_FRAME_RATE = 10.0  # KITTI sequences are recorded at 10 frames per second.
KITTI_IMAGE_EXT = ".png"
LABEL_COLUMNS = (17, 18)
_TYPE_COLUMN = 2


@dataclass
class KittiLabels:
    """A label file: the table plus the per-row fields the devkit uses to ignore objects.

    Attributes (N rows, aligned with ``table``):
        table: the boxes (see module doc).
        truncated: (N,) float64, KITTI truncation level (tracking: 0, 1, 2; -1 for DontCare).
        occluded: (N,) int64, KITTI occlusion level 0..3 (-1 for DontCare).
    """

    table: BoxTable
    truncated: np.ndarray
    occluded: np.ndarray


def kitti_class_id(name: str) -> int:
    """KITTI type name -> class id (see :data:`KITTI_CLASSES`); KeyError if unknown."""
    return KITTI_CLASSES[KITTI_CLASS_ALIASES.get(name, name)]


def kitti_ignore_mask(table: BoxTable) -> np.ndarray:
    """(N,) bool: rows that are DontCare regions."""
    return table.cls == DONT_CARE


def parse_kitti_labels(
    path: str | Path,
    classes: Collection[str] | None = None,
    info: SequenceInfo | None = None,
    clip: bool = True,
) -> KittiLabels:
    """Read a KITTI tracking label (or result) file.

    Args:
        classes: type names to keep (e.g. ``("Car", "Van", "DontCare")``); None keeps all.
        info: when given, frames must lie in 1..info.length and boxes are clipped to the image.
    """
    path = Path(path)
    rows = parse_rows(
        path, read_text(path), LABEL_COLUMNS, delimiter=None, text_columns=(_TYPE_COLUMN,)
    )
    if len(rows) == 0:
        empty = np.zeros(0)
        return KittiLabels(BoxTable.empty(), empty, empty.astype(np.int64))
    cls = _class_ids(path, rows)
    dont_care = cls == DONT_CARE
    frame = check_integer(path, rows, 0, "frame") + 1
    check_frame_range(path, rows.lines, frame, info.length if info is not None else None)
    track_id = _track_ids(path, rows, frame, dont_care)
    occluded, visibility = _visibility(path, rows, dont_care)
    box = checked_boxes(path, rows)
    if rows.n_columns == max(LABEL_COLUMNS):
        score = rows.values[:, -1]
    else:
        score = np.where(dont_care, 0.0, 1.0)
    box, keep = _kept_boxes(path, rows, cls, box, classes, info, clip)
    table = BoxTable(frame, track_id, box, score, cls, visibility).select(keep)
    return KittiLabels(table, rows.values[keep, 3], occluded[keep])


def _known_types() -> set[str]:
    return set(KITTI_CLASSES) | set(KITTI_CLASS_ALIASES)


def _class_ids(path: Path, rows) -> np.ndarray:
    names = rows.text[_TYPE_COLUMN]
    first_bad_row(
        path,
        rows.lines,
        ~np.isin(names, list(_known_types())),
        lambda i: f"unknown KITTI type {names[i][:30]!r} (expected one of {sorted(KITTI_CLASSES)})",
    )
    return np.array([kitti_class_id(n) for n in names], dtype=np.int64)


def _track_ids(path: Path, rows, frame: np.ndarray, dont_care: np.ndarray) -> np.ndarray:
    """Track ids, -1 on DontCare rows, unique per frame among the others."""
    track_id = check_integer(path, rows, 1, "track id")
    first_bad_row(
        path,
        rows.lines,
        (track_id < 0) & ~dont_care,
        lambda i: f"track id must be >= 0 (only DontCare rows have -1), got {track_id[i]}",
    )
    track_id = np.where(dont_care, -1, track_id)
    check_unique_ids(path, rows.lines[~dont_care], frame[~dont_care], track_id[~dont_care])
    return track_id


def _visibility(path: Path, rows, dont_care: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the occluded column, the visible fraction it stands for)."""
    occluded = check_integer(path, rows, 4, "occluded")
    first_bad_row(
        path,
        rows.lines,
        ~dont_care & ((occluded < 0) | (occluded >= len(KITTI_OCCLUSION_VISIBILITY))),
        lambda i: f"occluded must be 0, 1, 2 or 3, got {occluded[i]}",
    )
    level = np.clip(occluded, 0, len(KITTI_OCCLUSION_VISIBILITY) - 1)  # DontCare has -1
    return occluded, np.where(dont_care, 1.0, np.asarray(KITTI_OCCLUSION_VISIBILITY)[level])


def checked_boxes(path: Path, rows) -> np.ndarray:
    """(n, 4) left, top, right, bottom of KITTI tracking rows (columns 7-10), each checked to
    have right > left and bottom > top (the error names the file and line)."""
    box = rows.values[:, 6:10]
    first_bad_row(
        path,
        rows.lines,
        (box[:, 2] <= box[:, 0]) | (box[:, 3] <= box[:, 1]),
        lambda i: f"box needs right > left and bottom > top, got {box[i].tolist()}",
    )
    return box


def _kept_boxes(
    path: Path,
    rows,
    cls: np.ndarray,
    box: np.ndarray,
    classes: Collection[str] | None,
    info: SequenceInfo | None,
    clip: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """(the boxes, clipped to the image when ``info`` and ``clip``; the rows to keep: of
    ``classes``, and not wholly outside the image)."""
    keep = np.ones(len(rows), dtype=bool)
    if classes is not None:
        unknown = set(classes) - _known_types()
        if unknown:
            raise ValueError(f"unknown KITTI classes {sorted(unknown)}")
        keep &= np.isin(cls, [kitti_class_id(c) for c in classes])
    if info is not None and clip:
        box, outside = clip_boxes(box, info.width, info.height)
        warn_outside(path, rows.lines, outside & keep, info)
        keep &= ~outside
    return box, keep


def read_kitti_labels(
    path: str | Path,
    classes: Collection[str] | None = None,
    info: SequenceInfo | None = None,
    clip: bool = True,
) -> BoxTable:
    """The BoxTable of :func:`parse_kitti_labels` (see there for the arguments)."""
    return parse_kitti_labels(path, classes, info, clip).table


def kitti_sequence_info(root: str | Path, seq_id: int | str) -> SequenceInfo:
    """SequenceInfo of ``<root>/image_02/NNNN/``: length = number of ``.png`` images, size from
    the first image, 10 fps, image names 0-based (``image_start = 0``)."""
    name = _sequence_name(seq_id)
    image_dir = Path(root) / "image_02" / name
    if not image_dir.is_dir():
        raise InputError(image_dir, "KITTI image folder not found")
    images = sorted(image_dir.glob(f"*{KITTI_IMAGE_EXT}"))
    if not images:
        raise InputError(image_dir, f"no {KITTI_IMAGE_EXT} images in this folder")
    expected = [image_dir / f"{i:06d}{KITTI_IMAGE_EXT}" for i in range(len(images))]
    for found, wanted in zip(images, expected, strict=True):
        if found != wanted:
            raise InputError(wanted, f"missing (the folder holds {len(images)} images)")
    height, width = read_image(images[0]).shape[:2]
    return SequenceInfo(
        name=name,
        frame_rate=KITTI_FRAME_RATE,
        length=len(images),
        width=width,
        height=height,
        image_dir=image_dir,
        image_ext=KITTI_IMAGE_EXT,
        image_start=0,
    )


def load_kitti_sequence(
    root: str | Path,
    seq_id: int | str,
    classes: Collection[str] | None = None,
    with_labels: bool = True,
) -> Sequence:
    """A KITTI tracking sequence of the split folder ``root`` (holding ``image_02/``,
    ``label_02/``): info from the images, ground truth from ``label_02/NNNN.txt``.
    KITTI has no public detection files, so ``det`` is None."""
    root = Path(root)
    info = kitti_sequence_info(root, seq_id)
    gt = None
    if with_labels:
        gt = read_kitti_labels(root / "label_02" / f"{info.name}.txt", classes, info)
    return Sequence(info=info, root=root, gt=gt, det=None, source_format="kitti")


def _sequence_name(seq_id: int | str) -> str:
    text = str(seq_id)
    if not text.isdigit() or not text.isascii():
        raise ValueError(f"KITTI sequence id must be a number like 1 or '0001', got {seq_id!r}")
    return f"{int(text):04d}"
