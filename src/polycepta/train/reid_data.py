"""Images for training a person-ReID backbone: identity-balanced batches and augmentation.

Every image is decoded and resized once into one uint8 array (12,936 Market-1501 crops at
128x64 are 318 MB); batches index it. The recipe is the common strong baseline of
person ReID (Luo et al., "Bag of Tricks and a Strong Baseline for Deep Person
Re-identification", 2019): P identities x K images per batch, horizontal flip, pad-and-crop and
random erasing.

Shapes: ``N`` images, ``B = P * K`` images in a batch, ``(H, W)`` the input size.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from tqdm import tqdm

from polycepta.embedding.crops import normalise
from polycepta.embedding.reid_eval import query_gallery_split
from polycepta.io.frames import read_image
from polycepta.io.reid_folders import DISTRACTOR_ID, ReidImages, ReidSplit, validation_identities
from polycepta.train.reid_config import AugmentConfig


def held_out_split(images: ReidImages, fraction: float) -> tuple[ReidImages, ReidSplit]:
    """The training images (every identity but the held-out ones; distractors dropped) and
    the query / gallery split of the held-out identities (:func:`validation_identities`)."""
    images = images.subset(images.person > DISTRACTOR_ID)
    held_out = validation_identities(images.identities(), fraction)
    is_val = np.isin(images.person, held_out)
    return images.subset(~is_val), query_gallery_split(images.subset(is_val))


def load_crops(
    paths: tuple[Path, ...] | list[Path], size: tuple[int, int], progress: bool = True
) -> np.ndarray:
    """Decode and resize every image once: (N, H, W, 3) uint8 RGB."""
    height, width = size
    out = np.empty((len(paths), height, width, 3), dtype=np.uint8)
    for i, path in enumerate(tqdm(paths, desc="reading crops", unit="img", disable=not progress)):
        image = read_image(path)
        if image.shape[:2] == (height, width):
            out[i] = image
        else:
            cv2.resize(image, (width, height), dst=out[i], interpolation=cv2.INTER_LINEAR)
    return out


def identity_labels(images: ReidImages) -> np.ndarray:
    """(N,) int64 class of every image: its identity's rank, 0..C-1 for C identities."""
    return np.unique(images.person, return_inverse=True)[1].astype(np.int64).reshape(-1)


class IdentitySampler:
    """Batches of P identities x K images (torchreid's RandomIdentitySampler).

    An epoch shuffles each identity's images into groups of K (an identity with fewer than K
    images, or a last group short of K, is filled by drawing again from its images), shuffles
    all groups and serves them P at a time with P distinct identities, so every image is seen
    about once an epoch.
    """

    def __init__(self, labels: np.ndarray, identities: int, images: int):
        if identities < 2 or images < 1:
            raise ValueError(f"P must be >= 2 and K >= 1, got P={identities}, K={images}")
        self.p, self.k = identities, images
        order = np.argsort(labels, kind="stable")
        bounds = np.flatnonzero(np.diff(labels[order])) + 1
        self.groups = np.split(order, bounds)
        if len(self.groups) < identities:
            raise ValueError(f"{len(self.groups)} identities cannot fill P={identities}")

    def epoch(self, rng: np.random.Generator) -> Iterator[np.ndarray]:
        """Index arrays (P * K,), identity by identity (K consecutive rows share one)."""
        chunks: list[np.ndarray] = []
        owners: list[int] = []
        for owner, group in enumerate(self.groups):
            shuffled = rng.permutation(group)
            short = -len(shuffled) % self.k
            if short:
                shuffled = np.concatenate([shuffled, rng.choice(group, short)])
            for start in range(0, len(shuffled), self.k):
                chunks.append(shuffled[start : start + self.k])
                owners.append(owner)
        queue = list(rng.permutation(len(chunks)))
        while len(queue) >= self.p:
            batch, used, rest = [], set(), []
            for position, chunk in enumerate(queue):
                if owners[chunk] in used:
                    rest.append(chunk)
                    continue
                batch.append(chunks[chunk])
                used.add(owners[chunk])
                if len(batch) == self.p:
                    rest.extend(queue[position + 1 :])
                    break
            if len(batch) < self.p:
                return  # the remaining groups belong to fewer than P identities
            queue = rest
            yield np.concatenate(batch)

    def __len__(self) -> int:
        groups = sum(-(-len(g) // self.k) for g in self.groups)
        return groups // self.p


_MAX_ERASE_TRIES = 10


def augment(crops: np.ndarray, rng: np.random.Generator, config: AugmentConfig) -> torch.Tensor:
    """(B, H, W, 3) uint8 RGB -> (B, 3, H, W) float32 normalised, channels_last."""
    n, height, width, _ = crops.shape
    out = crops.copy()
    flip = rng.random(n) < config.flip
    out[flip] = out[flip, :, ::-1]
    pad = round(config.pad * height / 256)
    if pad > 0:
        padded = np.zeros((n, height + 2 * pad, width + 2 * pad, 3), dtype=np.uint8)
        padded[:, pad : pad + height, pad : pad + width] = out
        dy, dx = rng.integers(0, 2 * pad + 1, size=(2, n))
        for i in range(n):
            out[i] = padded[i, dy[i] : dy[i] + height, dx[i] : dx[i] + width]
    batch = normalise(out, channels_last=True).clone()
    for i in np.flatnonzero(rng.random(n) < config.erase):
        box = _erase_box(rng, height, width, config)
        if box is not None:
            y, x, h, w = box
            batch[i, :, y : y + h, x : x + w] = 0.0
    return batch


def _erase_box(rng, height: int, width: int, config: AugmentConfig):
    for _ in range(_MAX_ERASE_TRIES):
        area = rng.uniform(*config.erase_area) * height * width
        aspect = np.exp(rng.uniform(np.log(config.erase_aspect), -np.log(config.erase_aspect)))
        h, w = round(np.sqrt(area * aspect)), round(np.sqrt(area / aspect))
        if 0 < h < height and 0 < w < width:
            return int(rng.integers(0, height - h)), int(rng.integers(0, width - w)), h, w
    return None


@dataclass(frozen=True)
class MotIdentityConfig:
    """Which ground-truth boxes of MOT sequences become identity-labelled crops.

    Boxes are those of :class:`~polycepta.data.sequences.ObjectFilter` (pedestrians, considered,
    visibility >= its minimum) in the first half of each sequence (the training half; the
    second half stays held out for the appearance study and tracking). ``every_seconds``
    keeps one crop of an object per that many seconds: consecutive frames at 30 fps are near
    copies, which a batch-hard loss cannot learn from.
    """

    every_seconds: float = 0.5
    min_images: int = 4


def mot_identity_crops(
    folders: list[Path],
    size: tuple[int, int],
    config: MotIdentityConfig = MotIdentityConfig(),
    progress: bool = True,
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Crops (N, H, W, 3) uint8 of MOT ground-truth objects in their training halves, with
    identities (N,) int64 numbered 0.. across all sequences and one name per identity."""
    from polycepta.data.sequences import ObjectFilter, half_split
    from polycepta.embedding.crops import CropConfig, crop_pixels
    from polycepta.io.mot import load_sequence

    rules = ObjectFilter()
    crop = CropConfig(*size)
    crops, labels, names = [], [], []
    for folder in folders:
        sequence = load_sequence(folder, with_det=False)
        gt, info = sequence.gt, sequence.info
        if info.image_dir is None:
            continue  # annotations only (e.g. MOT15 ADL-Rundle-6): nothing to crop
        (first, last), _ = half_split(info.length)
        step = max(1, round(config.every_seconds * info.frame_rate))
        keep = (
            np.isin(gt.cls, rules.classes)
            & (gt.score > 0)
            & (gt.visibility >= rules.min_visibility)
            & (gt.frame >= first)
            & (gt.frame <= last)
            & ((gt.frame - first) % step == 0)
        )
        table = gt.select(keep)
        ids, counts = np.unique(table.track_id, return_counts=True)
        wanted = set(ids[counts >= config.min_images].tolist())
        label_of = {}
        frames = np.unique(table.frame)
        for frame in tqdm(frames, desc=f"cropping {info.name}", disable=not progress):
            rows = table.rows_at(int(frame))
            rows = rows[np.isin(table.track_id[rows], list(wanted))]
            if len(rows) == 0:
                continue
            cut, valid = crop_pixels(read_image(info.image_path(int(frame))), table.box[rows], crop)
            for crop_row, track in zip(cut[valid], table.track_id[rows][valid], strict=True):
                if track not in label_of:
                    label_of[track] = len(names)
                    names.append(f"{info.name}:{track}")
                crops.append(crop_row)
                labels.append(label_of[track])
    if not crops:
        return np.zeros((0, *size, 3), np.uint8), np.zeros(0, np.int64), []
    return np.stack(crops), np.asarray(labels, np.int64), names
