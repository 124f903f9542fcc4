"""Market-1501 identities as object sequences: many more people than the MOT training halves.

Issue 13: the appearance memory (ours) fitted on the ~115 detection-covered objects of the MOT
training halves does not carry to the held-out halves; it needs more identities. Market-1501's
crops are DPM detector boxes (detector-like, as the tracker sees them), in names
``PPPP_cCsS_FFFFFF_BB`` (:mod:`polycepta.io.reid_folders`).

One identity's crops, ordered by camera, camera sequence and frame, form one tracklet on a
common per-identity timeline (:func:`tracklet_frames`): consecutive crops of one pass in front
of a camera are ``pass_step`` timeline frames apart, and a change of camera (or sequence, or a
long pause) is a re-appearance after ``camera_gap`` frames. Identities are dealt into scenes of
``scene_size`` (seeded), all starting at frame 1, so that each has co-present others to be
confused with, as the memory fit and the appearance study count switches among.

The embeddings of every crop (optionally after a seeded detection-like box jitter) are computed
once per (folder, backbone, crop size, jitter, seed) and cached as one ``.npz`` file.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from polycepta.data.sequences import ObjectSequence
from polycepta.fields import option_field as _field
from polycepta.io.reid_folders import (
    DISTRACTOR_ID,
    MARKET_VALIDATION_FRACTION,
    ReidImages,
    read_reid_folder,
    validation_identities,
)
from polycepta.structures import PolyceptaError

IDENTITY_PARTS = ("train", "held-out", "all")
SCENE_RULES = ("random", "similar")
# Crops embedded per backbone call: large enough to amortise the call, small enough that a
# batch of 128x64 crops stays a few MB.
_EMBED_BATCH = 256
_HASH_CHARS = 12  # of sha1 digests in cache file names: enough to keep settings apart


@dataclass(frozen=True)
class TrackletConfig:
    """How Market-1501 crops become object sequences.

    identities: "train" the 651 identities the shipped ReID backbone was trained on (their
        embeddings are cleaner than an unseen person's), "held-out" the 100 it never saw
        (``io.reid_folders.validation_identities``: honest embeddings, for evaluation),
        "all" both.
    pass_step: timeline frames between consecutive crops of one pass. Market keeps about one
        crop a second of a walk (frame numbers 25-100 apart at 25 fps), so the appearance
        changes from one crop to the next as it does over 15-30 tracker frames, not one.
    pass_frames: a pause longer than this many camera frames between two crops of one camera
        sequence starts a new pass (the person came back), like a camera change.
    camera_gap: timeline frames of a re-appearance (camera change, new pass): 30, the longest
        gap the memory fit reads and a lost track is kept for (ByteTrack's 30-frame buffer).
    scene_size: identities per scene (co-present candidates, as in a MOT frame).
    scenes: how identities are dealt into scenes: "random" (seeded), or "similar": each scene
        a (seeded) random identity and its most similar unassigned others by the cosine of
        their mean embeddings. Sixteen random Market people are told apart almost always
        (the fit's loss starts near 0.003, no signal); look-alikes are the crowd crossings
        a tracker confuses.
    jitter: detection-like box noise: each crop is re-cut from its image with its centre moved
        by up to ``jitter`` of the box's width / height and each side scaled by a factor in
        [1 - jitter, 1 + jitter] (0: the crop as given).
    seed: of the jitter and of dealing identities into scenes.
    min_length: identities with fewer crops give no (t, t + k) pair worth keeping.
    """

    identities: str = _field(
        "train",
        "train: the 651 identities the shipped ReID backbone was trained on; held-out: the "
        "100 it never saw; all",
        IDENTITY_PARTS,
    )
    pass_step: int = _field(15, "timeline frames between crops of one pass")
    pass_frames: int = _field(250, "camera frames of a pause that starts a new pass")
    camera_gap: int = _field(30, "timeline frames of a camera change or a new pass")
    scene_size: int = _field(16, "identities per scene, co-present with each other")
    scenes: str = _field(
        "random",
        "random: identities dealt into scenes at random; similar: each scene a random "
        "identity and its look-alikes (hard negatives)",
        SCENE_RULES,
    )
    jitter: float = _field(
        0.0,
        "detection-like box noise: centre moved by up to this fraction of the box, sides "
        "scaled by 1 +- it, one seeded draw per crop",
    )
    seed: int = _field(0, "seed of the jitter and of dealing identities into scenes")
    min_length: int = _field(2, "identities with fewer crops are left out")

    def __post_init__(self) -> None:
        if self.identities not in IDENTITY_PARTS:
            raise PolyceptaError(
                f"identities must be one of {IDENTITY_PARTS}, got {self.identities!r}"
            )
        if min(self.pass_step, self.camera_gap, self.pass_frames) < 1 or self.scene_size < 2:
            raise PolyceptaError(
                "pass_step, pass_frames, camera_gap >= 1 and scene_size >= 2 are required"
            )
        if self.scenes not in SCENE_RULES:
            raise PolyceptaError(f"scenes must be one of {SCENE_RULES}, got {self.scenes!r}")
        if not 0.0 <= self.jitter < 1.0:
            raise PolyceptaError(f"jitter must be in [0, 1), got {self.jitter}")


def select_identities(images: ReidImages, part: str) -> ReidImages:
    """The images of the identities of ``part`` (:attr:`TrackletConfig.identities`);
    distractors are dropped."""
    images = images.subset(images.person > DISTRACTOR_ID)
    if part == "all":
        return images
    held_out_ids = validation_identities(images.identities(), MARKET_VALIDATION_FRACTION)
    held_out = np.isin(images.person, held_out_ids)
    return images.subset(held_out if part == "held-out" else ~held_out)


def tracklet_frames(
    camera: np.ndarray, sequence: np.ndarray, frame: np.ndarray, config: TrackletConfig
) -> tuple[np.ndarray, np.ndarray]:
    """One identity's timeline: (order (L,) of its crops by camera, sequence, frame; frames
    (L,) int64 on the timeline, from 1). A crop after the previous one in the same camera
    sequence within ``pass_frames`` is ``pass_step`` later, any other ``camera_gap`` later."""
    order = np.lexsort((frame, sequence, camera))
    cam, seq, fr = camera[order], sequence[order], frame[order]
    same_pass = (
        (cam[1:] == cam[:-1]) & (seq[1:] == seq[:-1]) & (fr[1:] - fr[:-1] <= config.pass_frames)
    )
    steps = np.where(same_pass, config.pass_step, config.camera_gap)
    return order, np.r_[1, 1 + np.cumsum(steps)].astype(np.int64)


def market_tracklets(
    images: ReidImages, embeddings: np.ndarray, config: TrackletConfig
) -> list[ObjectSequence]:
    """Object sequences of ``images`` (N) with their embeddings (N, d): one per identity with
    at least ``min_length`` crops, dealt into scenes ``market-000``, ``market-001``, ..."""
    ids = images.identities()
    scene_of = deal_scenes(ids, _mean_embeddings(images, embeddings, ids), config)
    out = []
    for person in ids:
        rows = np.flatnonzero(images.person == person)
        if len(rows) < config.min_length:
            continue
        order, frames = tracklet_frames(
            images.camera[rows], images.sequence[rows], images.frame[rows], config
        )
        out.append(
            ObjectSequence(
                scene=f"market-{scene_of[int(person)]:03d}",
                track_id=int(person),
                frames=frames,
                embeddings=embeddings[rows[order]].astype(np.float32),
            )
        )
    return out


def _mean_embeddings(images: ReidImages, embeddings: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """(I, d) mean unit embedding of each identity of ``ids``."""
    from polycepta.vectors import l2_normalise

    unit = l2_normalise(embeddings.astype(np.float64))
    return np.stack([unit[images.person == p].mean(0) for p in ids])


def deal_scenes(ids: np.ndarray, means: np.ndarray, config: TrackletConfig) -> dict[int, int]:
    """{identity: scene number} for ``ids`` (I,) with mean embeddings ``means`` (I, d), by
    ``config.scenes`` (see :class:`TrackletConfig`)."""
    order = np.random.default_rng(config.seed).permutation(len(ids))
    if config.scenes == "random":
        return {int(ids[j]): i // config.scene_size for i, j in enumerate(order)}
    unit = means / np.maximum(np.linalg.norm(means, axis=1, keepdims=True), 1e-12)
    free = np.ones(len(ids), bool)
    scene_of: dict[int, int] = {}
    for seed in order:
        if not free[seed]:
            continue
        similarity = np.where(free, unit @ unit[seed], -np.inf)  # the seed itself is first
        members = np.argsort(-similarity, kind="stable")[: min(config.scene_size, free.sum())]
        free[members] = False
        number = len(set(scene_of.values()))
        scene_of.update({int(ids[m]): number for m in members})
    return scene_of


def jitter_boxes(shape: tuple[int, int], count: int, jitter: float, rng) -> np.ndarray:
    """(count, 4) x1, y1, x2, y2 boxes around a full (H, W) crop, moved and scaled by up to
    ``jitter`` (see :class:`TrackletConfig`); the full crop itself when jitter is 0."""
    height, width = shape
    shift = rng.uniform(-jitter, jitter, size=(count, 2)) * (width, height)
    half = rng.uniform(1 - jitter, 1 + jitter, size=(count, 2)) * (width / 2, height / 2)
    centre = np.array([width / 2, height / 2]) + shift
    return np.hstack([centre - half, centre + half])


def _crop(path: Path, jitter: float, rng, crop) -> np.ndarray:
    """One image file re-cut at a jittered box (one draw of ``rng``) and resized, (h, w, 3)
    uint8; the whole image when the jittered box is not a valid crop (mostly outside)."""
    from polycepta.embedding.crops import crop_pixels
    from polycepta.io.frames import read_image

    image = read_image(path)
    crops, valid = crop_pixels(image, jitter_boxes(image.shape[:2], 1, jitter, rng), crop)
    if not valid[0]:
        full = np.array([[0.0, 0.0, image.shape[1], image.shape[0]]])
        crops, _ = crop_pixels(image, full, crop)
    return crops[0]


def embed_images(images: ReidImages, embedder, config: TrackletConfig, progress: bool = True):
    """(N, d) float32 embeddings of every image, each (jittered and) resized to the
    embedder's crop size."""
    from polycepta.embedding.crops import normalise

    rng = np.random.default_rng(config.seed)
    out = np.zeros((len(images), embedder.dim), np.float32)
    bar = tqdm(total=len(images), desc="embedding Market crops", unit="img", disable=not progress)
    for start in range(0, len(images), _EMBED_BATCH):
        paths = images.paths[start : start + _EMBED_BATCH]
        crops = [_crop(path, config.jitter, rng, embedder.crop) for path in paths]
        out[start : start + len(paths)] = embedder.embed_crops(normalise(np.stack(crops)))
        bar.update(len(paths))
    bar.close()
    return out


def cache_file(images: ReidImages, embedder, config: TrackletConfig, cache_dir=None) -> Path:
    """Where the embeddings of ``images`` for this backbone, crop size and jitter are kept."""
    from polycepta.embedding.weights import user_cache_dir

    names = "\n".join(str(Path(p).resolve()) for p in images.paths)
    digest = hashlib.sha1(names.encode()).hexdigest()[:_HASH_CHARS]
    folder = Path(cache_dir) if cache_dir is not None else user_cache_dir() / "embeddings"
    crop = embedder.crop
    return folder / (
        f"market_{digest}_{embedder.fingerprint[:_HASH_CHARS]}_{crop.height}x{crop.width}_"
        f"j{config.jitter:g}_s{config.seed}.npz"
    )


def cached_embeddings(
    images: ReidImages, embedder, config: TrackletConfig, cache_dir=None, progress: bool = True
) -> np.ndarray:
    """:func:`embed_images`, read from its cache file when that holds the same images."""
    from polycepta.io.files import atomic_write

    path = cache_file(images, embedder, config, cache_dir)
    names = np.array([Path(p).name for p in images.paths])
    if path.is_file():
        with np.load(path, allow_pickle=False) as data:
            same = str(data["fingerprint"]) == embedder.fingerprint
            if same and np.array_equal(data["names"], names):
                return data["embedding"]
    embeddings = embed_images(images, embedder, config, progress)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, suffix=".npz") as tmp:
        np.savez(
            tmp,
            names=names,
            embedding=embeddings,
            fingerprint=embedder.fingerprint,
            config=str(asdict(config)),
        )
    return embeddings


def load_market_tracklets(
    folder: str | Path,
    embedder,
    config: TrackletConfig = TrackletConfig(),
    cache_dir=None,
    progress: bool = True,
) -> list[ObjectSequence]:
    """The tracklets of a Market-style folder (``bounding_box_train`` or a root holding it),
    embedded once through the cache. Misnamed files are an InputError naming the file."""
    from polycepta.io.reid_folders import find_train_folder

    images = select_identities(read_reid_folder(find_train_folder(folder)), config.identities)
    if len(images) == 0:
        raise PolyceptaError(f"{folder}: no identities of part {config.identities!r}")
    embeddings = cached_embeddings(images, embedder, config, cache_dir, progress)
    return market_tracklets(images, embeddings, config)
