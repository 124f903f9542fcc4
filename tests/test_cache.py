"""The embedding cache: contents, incremental runs, staleness, damaged files."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import data_root
from polycepta.embedding.cache import (
    CacheError,
    CorruptCacheError,
    StaleCacheError,
    build_cache,
    cache_path,
    load_cache,
)
from polycepta.embedding.crops import CropConfig
from polycepta.embedding.embedder import Embedder
from polycepta.io.frames import read_image
from polycepta.structures import BoxTable, PolyceptaError, Sequence, SequenceInfo

SHARED = data_root().parent
MOT16_09 = SHARED / "data" / "MOT16" / "train" / "MOT16-09"
WEIGHTS = SHARED / "weights" / "mobilenet_v3_small_features_imagenet1k_v1.pt"
FRAMES = 6
DIM = 8
TINY_CROP = CropConfig(16, 8)


class FakeEmbedder:
    """Embedding = (x1, y1, x2, y2, mean of the box's pixels, frame brightness, 0, 0); counts calls.

    Boxes narrower than 2 px are invalid (embedding 0), as the real embedder's rule would do.
    """

    dim = DIM

    def __init__(self, crop: CropConfig = TINY_CROP, fail_on_call: int | None = None):
        self.crop = crop
        self.fingerprint = "fake-weights"
        self.calls: list[int] = []  # boxes per call
        self.fail_on_call = fail_on_call

    def __call__(self, image: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.fail_on_call is not None and len(self.calls) + 1 == self.fail_on_call:
            raise KeyboardInterrupt
        self.calls.append(len(boxes))
        return expected_embedding(image, boxes)

    def embed_crops(self, batch):
        raise NotImplementedError


def expected_embedding(image: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    out = np.zeros((len(boxes), DIM), np.float32)
    valid = (boxes[:, 2] - boxes[:, 0]) >= 2
    for i, (x1, y1, x2, y2) in enumerate(boxes.astype(int)):
        out[i, :4] = (x1, y1, x2, y2)
        out[i, 4] = image[y1:y2, x1:x2].mean()
        out[i, 5] = image.mean()
    out[~valid] = 0
    return out, valid


def make_sequence(folder: Path) -> Sequence:
    """6 frames of 48x64 PNGs; gt: track 1 every frame, track 2 in frames 2..5 (1 px wide in 3);
    det: one box per even frame."""
    image_dir = folder / "img1"
    image_dir.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for frame in range(1, FRAMES + 1):
        image = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
        cv2.imwrite(str(image_dir / f"{frame:06d}.png"), image)
    gt_rows = [(f, 1, (2 + f, 4, 20 + f, 40)) for f in range(1, FRAMES + 1)]
    gt_rows += [(f, 2, (30, 10, 50 if f != 3 else 31, 30)) for f in range(2, 6)]
    det_rows = [(f, -1, (10, 10, 30, 44)) for f in range(2, FRAMES + 1, 2)]
    info = SequenceInfo("tiny", 10.0, FRAMES, 64, 48, image_dir=image_dir, image_ext=".png")
    return Sequence(info=info, root=folder, gt=table(gt_rows), det=table(det_rows))


def table(rows) -> BoxTable:
    n = len(rows)
    return BoxTable(
        frame=[r[0] for r in rows],
        track_id=[r[1] for r in rows],
        box=[r[2] for r in rows],
        score=np.ones(n),
        cls=np.ones(n),
        visibility=np.linspace(0.2, 1.0, n),
    )


def expected_rows(sequence: Sequence, source: str = "gt") -> np.ndarray:
    t = getattr(sequence, source)
    out = np.zeros((len(t), DIM), np.float32)
    for i in range(len(t)):
        image = read_image(sequence.info.image_path(int(t.frame[i])))
        out[i] = expected_embedding(image, t.box[i : i + 1])[0][0]
    return out


@pytest.fixture
def seq(tmp_path) -> Sequence:
    return make_sequence(tmp_path / "tiny")


@pytest.fixture
def cache_dir(tmp_path) -> Path:
    return tmp_path / "cache"


class CountingReader:
    def __init__(self):
        self.paths: list[Path] = []

    def __call__(self, path):
        self.paths.append(Path(path))
        return read_image(path)


def test_contents_and_second_run_computes_nothing(seq, cache_dir):
    embedder = FakeEmbedder()
    assert isinstance(embedder, Embedder)
    reader = CountingReader()
    cached = build_cache(seq, embedder, cache_dir, progress=False, read_image=reader)
    # One decode and one embedder batch per frame, with all of that frame's boxes.
    assert len(reader.paths) == FRAMES == len(set(reader.paths))
    assert embedder.calls == [1, 2, 2, 2, 2, 1]
    gt = cached.gt
    assert cached.det is None and len(gt) == 10
    np.testing.assert_array_equal(gt.embedding, expected_rows(seq))
    assert gt.embedding.dtype == np.float32
    assert gt.valid.tolist() == [r != 7 for r in range(10)]  # row 7: track 2, frame 3, 1 px
    np.testing.assert_array_equal(gt.frame, seq.gt.frame)
    np.testing.assert_array_equal(gt.box, seq.gt.box)
    np.testing.assert_array_equal(gt.visibility, seq.gt.visibility)

    again = FakeEmbedder()
    second = build_cache(seq, again, cache_dir, progress=False)
    assert again.calls == []
    np.testing.assert_array_equal(second.gt.embedding, gt.embedding)
    loaded = load_cache(seq, again, cache_dir)
    np.testing.assert_array_equal(loaded.gt.embedding, gt.embedding)
    np.testing.assert_array_equal(loaded.gt.valid, gt.valid)


def test_lookup_by_frame_and_id(seq, cache_dir):
    gt = build_cache(seq, FakeEmbedder(), cache_dir, progress=False).gt
    rows = gt.lookup(np.array([1, 4, 4, 6, 9]), np.array([1, 2, 1, 2, 1]))
    assert rows.tolist() == [0, 8, 3, -1, -1]
    assert gt.frame[8] == 4 and gt.track_id[8] == 2


def test_interrupted_run_resumes(seq, cache_dir):
    with pytest.raises(KeyboardInterrupt):
        build_cache(seq, FakeEmbedder(fail_on_call=4), cache_dir, progress=False, chunk_frames=2)
    with pytest.raises(CacheError, match="incomplete"):
        load_cache(seq, FakeEmbedder(), cache_dir)
    resumed = FakeEmbedder()
    cached = build_cache(seq, resumed, cache_dir, progress=False)
    assert resumed.calls == [2, 2, 1]  # frames 4, 5, 6 only
    np.testing.assert_array_equal(cached.gt.embedding, expected_rows(seq))
    assert not list(cache_dir.glob(".*.tmp"))


def test_det_added_later_computes_only_det(seq, cache_dir):
    build_cache(seq, FakeEmbedder(), cache_dir, progress=False)
    embedder = FakeEmbedder()
    cached = build_cache(seq, embedder, cache_dir, include_det=True, progress=False)
    assert embedder.calls == [1, 1, 1]  # one det box in each even frame, gt reused
    np.testing.assert_array_equal(cached.det.embedding, expected_rows(seq, "det"))
    np.testing.assert_array_equal(cached.det.track_id, [-1, -1, -1])
    np.testing.assert_array_equal(cached.gt.embedding, expected_rows(seq))
    # gt-only runs keep the det part in the file.
    build_cache(seq, FakeEmbedder(), cache_dir, progress=False)
    assert load_cache(seq, FakeEmbedder(), cache_dir, include_det=True).det is not None


def test_crop_size_change_recomputes(seq, cache_dir):
    first = build_cache(seq, FakeEmbedder(CropConfig(16, 8)), cache_dir, progress=False)
    other = FakeEmbedder(CropConfig(32, 16))
    second = build_cache(seq, other, cache_dir, progress=False)
    assert sum(other.calls) == 10
    assert second.path != first.path and first.path.exists()  # both sizes are kept


def test_other_settings_make_the_file_stale(seq, cache_dir):
    build_cache(seq, FakeEmbedder(CropConfig(16, 8)), cache_dir, progress=False)
    changed = FakeEmbedder(CropConfig(16, 8, min_visible_fraction=0.9))  # same file name
    with pytest.raises(StaleCacheError, match="other crop; pass --rebuild"):
        build_cache(seq, changed, cache_dir, progress=False, strict=True)
    with pytest.warns(UserWarning, match="other crop; recomputing"):
        build_cache(seq, changed, cache_dir, progress=False)
    assert sum(changed.calls) == 10


def test_changed_boxes_make_the_source_stale(seq, cache_dir):
    build_cache(seq, FakeEmbedder(), cache_dir, progress=False)
    box = seq.gt.box.copy()
    box[0, 2] += 1.0
    moved = replace(seq, gt=replace(seq.gt, box=box, _frame_index=None))
    with pytest.raises(StaleCacheError, match="gt boxes of tiny changed"):
        load_cache(moved, FakeEmbedder(), cache_dir)
    embedder = FakeEmbedder()
    with pytest.warns(UserWarning, match="gt boxes of tiny changed"):
        cached = build_cache(moved, embedder, cache_dir, progress=False)
    assert sum(embedder.calls) == 10
    assert cached.gt.embedding[0, 2] == box[0, 2]


def test_truncated_file(seq, cache_dir):
    path = build_cache(seq, FakeEmbedder(), cache_dir, progress=False).path
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    message = f"cache file {path} is truncated/corrupt"
    with pytest.raises(CorruptCacheError, match="delete it or pass --rebuild") as info:
        build_cache(seq, FakeEmbedder(), cache_dir, progress=False, strict=True)
    assert message in str(info.value)
    with pytest.raises(CorruptCacheError):
        load_cache(seq, FakeEmbedder(), cache_dir)
    embedder = FakeEmbedder()
    with pytest.warns(UserWarning, match="truncated/corrupt.*rebuilding"):
        cached = build_cache(seq, embedder, cache_dir, progress=False)
    assert sum(embedder.calls) == 10
    np.testing.assert_array_equal(cached.gt.embedding, expected_rows(seq))
    np.testing.assert_array_equal(load_cache(seq, embedder, cache_dir).gt.valid, cached.gt.valid)


def test_rebuild_ignores_the_file(seq, cache_dir):
    build_cache(seq, FakeEmbedder(), cache_dir, progress=False)
    embedder = FakeEmbedder()
    build_cache(seq, embedder, cache_dir, progress=False, rebuild=True)
    assert sum(embedder.calls) == 10


def test_default_dir_and_errors(seq, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    path = cache_path(seq, FakeEmbedder())
    assert path.parent == tmp_path / "xdg" / "polycepta" / "embeddings"
    assert path.name.startswith("tiny_") and path.name.endswith("_16x8.npz")
    with pytest.raises(CacheError, match="no embedding cache for tiny"):
        load_cache(seq, FakeEmbedder())
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(CacheError, match="cannot write embedding cache"):
        build_cache(seq, FakeEmbedder(), blocker / "sub", progress=False)
    with pytest.raises(PolyceptaError, match="tiny has no ground truth"):
        build_cache(replace(seq, gt=None), FakeEmbedder(), tmp_path, progress=False)


def test_real_mot16_09_first_frames(tmp_path):
    if not (MOT16_09 / "gt" / "gt.txt").is_file() or not WEIGHTS.is_file():
        pytest.skip(f"needs MOT16-09 at {MOT16_09} and weights at {WEIGHTS}")
    from polycepta.embedding.embedder import make_embedder
    from polycepta.io.mot import load_sequence

    full = load_sequence(MOT16_09)
    first = 5
    seq = replace(
        full,
        gt=full.gt.select(full.gt.frame <= first),
        det=full.det.select(full.det.frame <= first),
    )
    embedder = make_embedder("torch", weights=WEIGHTS, threads=2)
    cached = build_cache(seq, embedder, tmp_path, include_det=True, progress=False)
    assert len(cached.gt) == len(seq.gt) > 5 * first
    assert cached.gt.embedding.shape == (len(seq.gt), 576)
    rows = seq.gt.rows_at(3)
    direct, valid = embedder(read_image(seq.info.image_path(3)), seq.gt.box[rows])
    np.testing.assert_allclose(cached.gt.embedding[rows], direct, atol=1e-5, rtol=0)
    np.testing.assert_array_equal(cached.gt.valid[rows], valid)
    assert cached.det is not None and cached.det.valid.mean() > 0.5


def test_a_misnumbered_image_folder_is_refused_before_anything_is_cached(tmp_path):
    from polycepta.data.synthetic import SyntheticConfig, write_sequence
    from polycepta.embedding.cache import build_cache
    from polycepta.embedding.embedder import make_embedder
    from polycepta.io.mot import load_sequence
    from polycepta.structures import InputError

    folder = write_sequence(tmp_path / "data", SyntheticConfig(name="S", n_frames=5))
    for image in sorted((folder / "img1").glob("*.jpg")):  # 1-based -> 0-based
        image.rename(image.with_name(f"{int(image.stem) - 1:06d}.jpg"))
    sequence = load_sequence(folder, with_gt=True)
    embedder = make_embedder("torch", random_init=True, threads=1)
    with pytest.raises(InputError, match=r"missing \(first: 000005\.jpg\)"):
        build_cache(sequence, embedder, tmp_path / "cache", progress=False)
    assert not list((tmp_path / "cache").glob("*.npz"))
