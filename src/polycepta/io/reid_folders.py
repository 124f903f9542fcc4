"""Person re-identification folders in Market-1501 naming.

A file is ``PPPP_cCsS_FFFFFF_BB.jpg``: identity ``PPPP`` (``-1`` junk, ``0000`` distractor),
camera ``C``, camera sequence ``S``, frame ``FFFFFF`` of that sequence, box ``BB`` in that frame.
A folder is read strictly: a name that does not follow the pattern is an error naming the file,
never skipped, so a typo cannot silently drop an identity.

Layouts understood by :func:`find_reid_split`: a Market-style root (``bounding_box_train``,
``bounding_box_test``, ``query``) or a pair of folders given directly.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from polycepta.io.frames import IMAGE_EXTENSIONS
from polycepta.structures import InputError, PolyceptaError

JUNK_ID = -1
DISTRACTOR_ID = 0
_NAME = re.compile(r"^(-1|\d{4})_c(\d)s(\d)_(\d{6})_(\d{2})$")
TRAIN_FOLDER, GALLERY_FOLDER, QUERY_FOLDER = "bounding_box_train", "bounding_box_test", "query"


@dataclass(frozen=True)
class ReidImages:
    """The images of one ReID folder, sorted by file name (N images).

    Attributes:
        paths: (N,) file paths.
        person: (N,) int64 identity (-1 junk, 0 distractor).
        camera: (N,) int64 camera number (1-based, as in the names).
        sequence: (N,) int64 camera sequence.
        frame: (N,) int64 frame within that camera sequence.
    """

    paths: tuple[Path, ...]
    person: np.ndarray
    camera: np.ndarray
    sequence: np.ndarray
    frame: np.ndarray

    def __len__(self) -> int:
        return len(self.paths)

    def subset(self, keep: np.ndarray) -> ReidImages:
        """The images where the boolean mask ``keep`` (N,) is true (or at integer indices)."""
        index = np.flatnonzero(keep) if np.asarray(keep).dtype == bool else np.asarray(keep)
        return ReidImages(
            tuple(self.paths[i] for i in index),
            self.person[index],
            self.camera[index],
            self.sequence[index],
            self.frame[index],
        )

    def identities(self) -> np.ndarray:
        """Sorted distinct identities that are neither junk nor distractors."""
        ids = np.unique(self.person)
        return ids[ids > DISTRACTOR_ID]


def parse_reid_name(path: Path) -> tuple[int, int, int, int]:
    """(person, camera, sequence, frame) of a Market-1501 file name; InputError otherwise."""
    match = _NAME.match(path.stem)
    if match is None:
        raise InputError(
            path,
            "file name does not follow Market-1501 naming PPPP_cCsS_FFFFFF_BB (e.g. "
            "0002_c1s1_000451_03.jpg; identity -1 is junk, 0000 a distractor)",
        )
    person, camera, sequence, frame, _ = match.groups()
    if int(camera) < 1:
        raise InputError(path, f"camera number must be 1 or more, got c{camera}")
    return int(person), int(camera), int(sequence), int(frame)


def read_reid_folder(folder: str | Path, keep_junk: bool = False) -> ReidImages:
    """Every image of a Market-style folder (junk ``-1`` left out unless ``keep_junk``).

    Raises:
        InputError: the folder is missing or holds no image, or an image is misnamed.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "ReID image folder not found")
    files = sorted(
        p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS and p.is_file()
    )
    if not files:
        raise InputError(folder, f"no images ({', '.join(IMAGE_EXTENSIONS)}) in the folder")
    fields = np.array([parse_reid_name(p) for p in files], dtype=np.int64).reshape(-1, 4)
    images = ReidImages(tuple(files), *fields.T.copy())
    if not keep_junk:
        images = images.subset(images.person != JUNK_ID)
    return images


@dataclass(frozen=True)
class ReidSplit:
    """A query set searched against a gallery."""

    query: ReidImages
    gallery: ReidImages


def find_reid_split(query_or_root: str | Path, gallery: str | Path | None = None) -> ReidSplit:
    """A query/gallery pair: two folders, or a Market-style root with ``query`` and
    ``bounding_box_test``."""
    root = Path(query_or_root)
    if gallery is not None:
        return ReidSplit(read_reid_folder(root), read_reid_folder(gallery))
    if (root / QUERY_FOLDER).is_dir() and (root / GALLERY_FOLDER).is_dir():
        return ReidSplit(
            read_reid_folder(root / QUERY_FOLDER), read_reid_folder(root / GALLERY_FOLDER)
        )
    raise PolyceptaError(
        f"{root}: give QUERY_DIR GALLERY_DIR, or a Market-style root holding "
        f"{QUERY_FOLDER}/ and {GALLERY_FOLDER}/"
    )


def find_train_folder(path: str | Path) -> Path:
    """``path`` itself when it holds images, else its ``bounding_box_train`` folder."""
    path = Path(path)
    if (path / TRAIN_FOLDER).is_dir():
        return path / TRAIN_FOLDER
    if path.is_dir():
        return path
    raise InputError(path, "ReID training folder not found")


# Held-out validation identities of Market-1501's training split: 100 of its 751, at sorted
# positions round(7.51 i), i = 0..99 (every 7th or 8th, spread over the whole id range and so
# over the collection). docs/reid.md lists them.
MARKET_VALIDATION_FRACTION = 100 / 751


def validation_identities(identities: np.ndarray, fraction: float) -> np.ndarray:
    """The identities held out for validation: round(fraction * len) of them, at sorted
    positions round(i * len / count) (for Market-1501's 751 and 100/751: round(7.51 i))."""
    ids = np.sort(np.asarray(identities))
    count = max(1, round(len(ids) * fraction)) if fraction > 0 else 0
    if count == 0:
        return ids[:0]
    positions = np.unique(np.round(np.arange(count) * (len(ids) / count)).astype(int))
    return ids[positions[positions < len(ids)]]
