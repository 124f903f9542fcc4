"""Market-1501 tracklets (data/market_tracklets.py) and the memory fit over them."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from polycepta.data.market_tracklets import (
    TrackletConfig,
    deal_scenes,
    jitter_boxes,
    load_market_tracklets,
    market_tracklets,
    select_identities,
    tracklet_frames,
)
from polycepta.data.sequences import ObjectSequence
from polycepta.embedding.crops import CropConfig
from polycepta.io.reid_folders import read_reid_folder
from polycepta.structures import InputError, PolyceptaError
from polycepta.train.config import MemoryFitConfig
from polycepta.train.memory_fit import buckets, fit_memory


class FakeEmbedder:
    """Mean colour of the crop per channel: (n, 3, h, w) -> (n, 3); counts its calls."""

    dim = 3
    crop = CropConfig(16, 8)
    fingerprint = "fake-embedder"

    def __init__(self):
        self.calls = 0

    def embed_crops(self, batch: torch.Tensor) -> np.ndarray:
        self.calls += 1
        return batch.mean(dim=(2, 3)).numpy()


# (identity, camera, sequence, frame): identity 2's crops out of order on purpose.
NAMES = [
    (2, 2, 1, 10),
    (2, 1, 1, 151),
    (2, 1, 1, 100),
    (2, 1, 2, 5),
    (5, 3, 1, 7),
    (5, 3, 1, 400),
    (7, 1, 1, 1),
    (7, 1, 1, 26),
    (9, 4, 1, 50),
    (9, 5, 1, 50),
]


def market_folder(root: Path, names=NAMES) -> Path:
    """A tiny Market-style folder: 32x16 images, identity p filled with grey 20 p."""
    folder = root / "bounding_box_train"
    folder.mkdir(parents=True)
    for person, camera, sequence, frame in names:
        image = np.full((32, 16, 3), 20 * person, np.uint8)
        name = f"{person:04d}_c{camera}s{sequence}_{frame:06d}_01.jpg"
        cv2.imwrite(str(folder / name), image)
    return folder


def test_timeline_steps_within_a_pass_and_jumps_at_a_camera_change():
    # by camera, sequence, frame: (1,1,100) (1,1,151) (1,2,5) (2,1,10) (2,1,400)
    camera = np.array([1, 1, 2, 1, 2])
    sequence = np.array([1, 1, 1, 2, 1])
    frame = np.array([100, 151, 10, 5, 400])
    order, frames = tracklet_frames(camera, sequence, frame, TrackletConfig())
    assert order.tolist() == [0, 1, 3, 2, 4]
    # +15 same pass (51 frames apart), +30 new sequence, +30 new camera, +30 pause of 390 > 250
    assert frames.tolist() == [1, 16, 46, 76, 106]
    config = TrackletConfig(pass_step=2, camera_gap=9, pass_frames=400)
    assert tracklet_frames(camera, sequence, frame, config)[1].tolist() == [1, 3, 12, 21, 23]


def test_held_out_identities_are_the_validation_ones(tmp_path):
    images = read_reid_folder(market_folder(tmp_path))
    # 4 identities x 100/751 -> round(0.53) = 1 held out, at sorted position 0: identity 2
    assert select_identities(images, "held-out").identities().tolist() == [2]
    assert select_identities(images, "train").identities().tolist() == [5, 7, 9]
    assert select_identities(images, "all").identities().tolist() == [2, 5, 7, 9]


def test_tracklets_are_ordered_and_dealt_into_scenes(tmp_path):
    images = read_reid_folder(market_folder(tmp_path))
    embeddings = np.arange(len(images), dtype=np.float32)[:, None] * np.ones((1, 2), np.float32)
    objects = market_tracklets(images, embeddings, TrackletConfig(scene_size=2))
    by_id = {o.track_id: o for o in objects}
    assert sorted(by_id) == [2, 5, 7, 9]
    # sorted file names: identity 2's rows 0..3 are c1s1_100, c1s1_151, c1s2_5, c2s1_10
    assert by_id[2].embeddings[:, 0].tolist() == [0, 1, 2, 3]
    assert by_id[2].frames.tolist() == [1, 16, 46, 76]
    assert by_id[7].frames.tolist() == [1, 16]
    assert by_id[9].frames.tolist() == [1, 31]  # camera 4 -> 5
    scenes = [o.scene for o in objects]
    assert sorted(scenes) == ["market-000", "market-000", "market-001", "market-001"]


def test_no_jitter_is_the_whole_crop_and_jitter_stays_in_bounds():
    rng = np.random.default_rng(0)
    assert jitter_boxes((128, 64), 1, 0.0, rng).tolist() == [[0.0, 0.0, 64.0, 128.0]]
    boxes = jitter_boxes((128, 64), 1000, 0.1, rng)
    centre = (boxes[:, :2] + boxes[:, 2:]) / 2
    size = boxes[:, 2:] - boxes[:, :2]
    assert np.all(np.abs(centre - (32, 64)) <= (6.4, 12.8))
    assert np.all((size >= (0.9 * 64, 0.9 * 128)) & (size <= (1.1 * 64, 1.1 * 128)))


def test_load_embeds_once_through_the_cache(tmp_path):
    folder = market_folder(tmp_path / "data")
    embedder = FakeEmbedder()
    config = TrackletConfig(identities="all", scene_size=2)
    objects = load_market_tracklets(folder.parent, embedder, config, tmp_path / "cache", False)
    assert embedder.calls == 1  # 10 images, one batch
    grey = {o.track_id: o.embeddings for o in objects}
    # grey 20 p normalised by ImageNet statistics, channel 0: (20 p / 255 - 0.485) / 0.229
    expected = (20 * 7 / 255 - 0.485) / 0.229
    assert grey[7][:, 0] == pytest.approx([expected, expected], abs=0.02)
    again = load_market_tracklets(folder, embedder, config, tmp_path / "cache", False)
    assert embedder.calls == 1
    assert all(
        np.array_equal(a.embeddings, b.embeddings) for a, b in zip(objects, again, strict=True)
    )
    jittered = TrackletConfig(identities="all", scene_size=2, jitter=0.1)
    load_market_tracklets(folder, embedder, jittered, tmp_path / "cache", False)
    assert embedder.calls == 2  # another cache file


def test_bad_file_name_names_the_file(tmp_path):
    folder = market_folder(tmp_path)
    cv2.imwrite(str(folder / "0003_camera1_01.jpg"), np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(InputError, match=r"0003_camera1_01\.jpg: file name does not follow"):
        load_market_tracklets(folder, FakeEmbedder(), TrackletConfig(), progress=False)


def test_config_is_checked():
    for bad in ({"identities": "val"}, {"scene_size": 1}, {"jitter": 1.0}, {"camera_gap": 0}):
        with pytest.raises(PolyceptaError):
            TrackletConfig(**bad)


def test_real_market_folder_gives_tracklets_of_the_held_out_identities(shared_data):
    folder = shared_data / "Market-1501" / "bounding_box_train"
    if not folder.is_dir():
        pytest.skip(f"Market-1501 not found at {folder}")
    images = select_identities(read_reid_folder(folder), "held-out")
    assert len(images.identities()) == 100
    embeddings = np.zeros((len(images), 4), np.float32)
    objects = market_tracklets(images, embeddings, TrackletConfig())
    assert len(objects) == 100
    assert all(np.all(np.diff(o.frames) > 0) for o in objects)
    assert {int(d) for o in objects for d in np.diff(o.frames)} == {15, 30}


def _objects(scene: str, lengths, dim=8, seed=0):
    rng = np.random.default_rng(seed)
    return [
        ObjectSequence(scene, i, np.arange(1, n + 1) * 15, rng.normal(size=(n, dim)).astype("f4"))
        for i, n in enumerate(lengths)
    ]


def test_buckets_keep_scenes_whole_and_sort_by_length():
    a, b, c = _objects("a", [2, 3]), _objects("b", [5]), _objects("c", [4, 4])
    # longest first a (3), then c (4), then b (5); cells 12: 4 x 4 = 16 > 12 starts a bucket
    assert [[o.scene for o in g] for g in buckets(b + c + a, 12)] == [["a", "a"], ["c", "c"], ["b"]]
    assert [[o.scene for o in g] for g in buckets(b + c + a, 16)] == [["a", "a", "c", "c"], ["b"]]


def test_memory_fit_over_buckets_is_the_one_batch_fit():
    """Market-like tracklets (pairs at gaps 15 and 30 only) beside MOT-like objects (gap 1):
    padding by bucket does not change the loss, and gaps without pairs are left out."""
    from polycepta.appearance.model import Polycepta, PolyceptaConfig

    objects = _objects("market-000", [6, 4, 5], dim=576) + _objects("mot", [3, 3], dim=576)
    for o in objects[-2:]:
        o.frames = np.arange(1, 4)  # consecutive frames: pairs at gap 1 only
    losses = {}
    for cells in (1, 1 << 20):
        torch.manual_seed(0)
        cell = Polycepta(PolyceptaConfig(memory="gated")).eval()
        config = MemoryFitConfig(gaps=(1, 15, 30), steps=3)
        losses[cells] = fit_memory(cell, objects, config, progress=False, bucket_cells=cells)
    assert losses[1] == pytest.approx(losses[1 << 20], rel=1e-5)
    assert losses[1][-1] < losses[1][0]


def test_train_with_market_fits_the_memory_on_both_sources(synthetic_sequence, tmp_path):
    from polycepta.appearance.checkpoint import load_polycepta
    from polycepta.cli import main

    folder = market_folder(tmp_path / "market")
    out, cache = tmp_path / "memory.pt", tmp_path / "cache"
    argv = ["train", synthetic_sequence, "--out", out, "--epochs", 1, "--memory", "gated"]
    argv += ["--market", folder, "--market-identities", "all", "--market-jitter", 0.05]
    argv += ["--boxes", "det", "--cache-dir", cache, "--quiet"]
    assert main([str(a) for a in argv]) == 0
    model, meta = load_polycepta(out)
    assert model.use_memory
    assert meta["boxes"] == "det"
    assert meta["market"]["tracklets"] == 4 and meta["market"]["for"] == "memory"
    assert meta["market"]["config"]["jitter"] == 0.05
    assert meta["memory_fit"]["objects"] == meta["train_objects"] + 4


def test_train_help_states_the_market_defaults(capsys):
    from polycepta.cli import main

    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for words in (
        "--market DIR",
        "(default: memory)",
        "(default: train)",
        "(default: 0)",
        "(default: 15)",
        "(default: 30)",
        "(default: 16)",
        "--boxes {gt,det}",
    ):
        assert words in text, words


def test_market_with_finetuning_is_refused(synthetic_sequence, tmp_path):
    from polycepta.cli import main

    argv = ["train", synthetic_sequence, "--market", tmp_path, "--finetune-backbone"]
    assert main([str(a) for a in argv]) == 2


def test_a_saturated_gate_after_an_objects_end_gives_no_nan():
    """Padding after a short object's end is not fed to its memory: with a gate of 1 the
    zero padding used to empty the memory, whose norm then had a NaN gradient."""
    from polycepta.appearance.model import Polycepta, PolyceptaConfig

    torch.manual_seed(0)
    cell = Polycepta(PolyceptaConfig(memory="gated")).eval()
    with torch.no_grad():
        cell.memory_gate.bias.fill_(50.0)  # sigmoid(50) == 1 in float32
    objects = _objects("s", [6, 2, 4], dim=576)
    for o in objects:
        o.frames = np.arange(1, len(o) + 1)
    losses = fit_memory(cell, objects, MemoryFitConfig(gaps=(1, 2), steps=2), progress=False)
    assert np.isfinite(losses).all()
    assert all(torch.isfinite(p).all() for p in cell.memory_parameters())


def test_similar_scenes_gather_look_alikes():
    ids = np.array([3, 4, 5, 6])
    # 3 and 5 look alike, 4 and 6 look alike
    means = np.array([[1.0, 0.0], [0.0, 1.0], [0.9, 0.1], [0.1, 0.9]])
    scenes = deal_scenes(ids, means, TrackletConfig(scene_size=2, scenes="similar"))
    assert scenes[3] == scenes[5] and scenes[4] == scenes[6] and scenes[3] != scenes[4]
    assert sorted(scenes.values()) == [0, 0, 1, 1]
    # random: a seeded permutation in chunks of 2
    order = np.random.default_rng(0).permutation(4)
    random = deal_scenes(ids, means, TrackletConfig(scene_size=2))
    assert random == {int(ids[j]): i // 2 for i, j in enumerate(order)}
