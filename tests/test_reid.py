"""Person-ReID data, metrics and training of the backbone (train-reid, eval-reid)."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from polycepta.cli import main
from polycepta.embedding.backbone import (
    SHIPPED_BACKBONE,
    Backbone,
    backbone_fingerprint,
    load_backbone,
    read_backbone_file,
    save_backbone_file,
)
from polycepta.embedding.reid_eval import query_mask, reid_scores
from polycepta.io.reid_folders import (
    find_reid_split,
    parse_reid_name,
    read_reid_folder,
    validation_identities,
)
from polycepta.structures import InputError, PolyceptaError
from polycepta.train.reid_backbone import batch_hard_triplet
from polycepta.train.reid_config import AugmentConfig, ReidTrainConfig
from polycepta.train.reid_data import (
    IdentitySampler,
    augment,
)

COLOURS = [(220, 30, 30), (30, 200, 40), (40, 60, 230), (230, 220, 40), (200, 40, 210),
           (40, 210, 220), (250, 140, 20), (120, 120, 120)]  # fmt: skip


def write_reid_folder(folder, identities=8, cameras=2, images=3, seed=0):
    """Market-named 32x16 crops: each identity a coloured figure, noise per image."""
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    for person in range(1, identities + 1):
        for camera in range(1, cameras + 1):
            for frame in range(images):
                image = rng.integers(0, 60, (32, 16, 3)).astype(np.uint8)
                image[4:28, 3:13] = COLOURS[(person - 1) % len(COLOURS)]
                image[16 + (person % 3) * 4 : 20 + (person % 3) * 4, 3:13] //= 2
                name = f"{person:04d}_c{camera}s1_{frame * 25:06d}_01.jpg"
                cv2.imwrite(str(folder / name), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    return folder


@pytest.fixture
def imagenet_like(tmp_path):
    """A features-only checkpoint of a random backbone (stands in for ImageNet weights)."""
    path = tmp_path / "features.pt"
    torch.save(load_backbone(random_init=True).state_dict(), path)
    return path


def test_names_parse_and_misnamed_files_are_errors(tmp_path):
    assert parse_reid_name(tmp_path / "0002_c1s1_000451_03.jpg") == (2, 1, 1, 451)
    assert parse_reid_name(tmp_path / "-1_c3s2_001000_00.jpg")[0] == -1
    folder = write_reid_folder(tmp_path / "f", identities=2, cameras=1, images=1)
    cv2.imwrite(str(folder / "-1_c1s1_000000_00.jpg"), np.zeros((8, 8, 3), np.uint8))
    cv2.imwrite(str(folder / "0000_c1s1_000000_00.jpg"), np.zeros((8, 8, 3), np.uint8))
    images = read_reid_folder(folder)
    assert sorted(images.person.tolist()) == [0, 1, 2]  # junk left out, distractor kept
    assert images.identities().tolist() == [1, 2]
    (folder / "person7.jpg").write_bytes(b"x")
    with pytest.raises(InputError, match=r"person7\.jpg.*Market-1501 naming"):
        read_reid_folder(folder)
    with pytest.raises(InputError, match="not found"):
        read_reid_folder(tmp_path / "missing")
    with pytest.raises(PolyceptaError, match="QUERY_DIR GALLERY_DIR"):
        find_reid_split(tmp_path)


def test_scores_match_a_hand_computed_ranking():
    # Query: person 1, camera 1. Gallery by similarity: [p1 c1 (removed: same camera), p2,
    # p1 c2, p3, p1 c3]. After removal the matches are at ranks 2 and 4: AP = (1/2 + 2/4) / 2.
    query = np.array([[1.0, 0.0]])
    angles = np.radians([0, 10, 20, 30, 40])
    gallery = np.stack([np.cos(angles), np.sin(angles)], 1)
    scores = reid_scores(
        query, np.array([1]), np.array([1]),
        gallery, np.array([1, 2, 1, 3, 1]), np.array([1, 1, 2, 2, 3]),
    )  # fmt: skip
    assert scores.rank(1) == 0.0 and scores.rank(2) == 1.0 and scores.rank(5) == 1.0
    assert scores.mean_ap == pytest.approx(0.5)
    with pytest.raises(PolyceptaError, match="no query has a match"):
        reid_scores(query, np.array([9]), np.array([1]), gallery, np.ones(5, int), np.ones(5, int))
    # A distractor (identity 0) query matches no one, not the gallery's other distractors.
    two = np.concatenate([query, query])
    both = reid_scores(
        two, np.array([1, 0]), np.array([1, 1]),
        gallery, np.array([1, 0, 1, 3, 0]), np.array([1, 2, 2, 2, 3]),
    )  # fmt: skip
    assert both.queries == 1 and both.mean_ap == pytest.approx(1 / 2)  # p1 at rank 2 only


def test_validation_identities_are_fixed_and_spread():
    ids = np.arange(1, 752) * 2  # 751 identities, any numbering
    held = validation_identities(ids, 100 / 751)
    assert len(held) == 100 and held[0] == 2 and held[1] == ids[8] and held[-1] == ids[743]
    assert np.all(np.diff(np.searchsorted(ids, held)) >= 7)


def test_query_mask_takes_first_image_per_identity_and_camera(tmp_path):
    images = read_reid_folder(write_reid_folder(tmp_path / "f", identities=3, cameras=2))
    mask = query_mask(images)
    assert mask.sum() == 6
    keys = set(zip(images.person[mask].tolist(), images.camera[mask].tolist(), strict=True))
    assert len(keys) == 6 and (images.frame[mask] == 0).all()


@settings(max_examples=30, deadline=None)
@given(
    sizes=st.lists(st.integers(1, 9), min_size=4, max_size=12),
    p=st.integers(2, 4),
    k=st.integers(1, 4),
    seed=st.integers(0, 1000),
)
def test_sampler_batches_are_p_distinct_identities_of_k_images(sizes, p, k, seed):
    labels = np.repeat(np.arange(len(sizes)), sizes)
    sampler = IdentitySampler(labels, p, k)
    seen = set()
    for rows in sampler.epoch(np.random.default_rng(seed)):
        groups = labels[rows].reshape(p, k)
        assert (groups == groups[:, :1]).all()  # K rows share an identity
        assert len(set(groups[:, 0].tolist())) == p  # P distinct identities
        seen.update(rows.tolist())
    assert seen <= set(range(len(labels)))


def test_sampler_covers_every_image_once_an_epoch():
    labels = np.repeat(np.arange(20), 4)
    batches = list(IdentitySampler(labels, 4, 4).epoch(np.random.default_rng(0)))
    rows = np.concatenate(batches)
    assert len(batches) == 5 and sorted(rows.tolist()) == list(range(80))


def test_augment_flip_only_mirrors_and_normalises():
    crops = np.random.default_rng(0).integers(0, 255, (3, 8, 4, 3)).astype(np.uint8)
    out = augment(crops, np.random.default_rng(0), AugmentConfig(flip=1.0, pad=0, erase=0.0))
    assert out.shape == (3, 3, 8, 4)
    expected = (crops[0, :, ::-1, 0] / 255.0 - 0.485) / 0.229
    np.testing.assert_allclose(out[0, 0].numpy(), expected, atol=1e-5)
    erased = augment(crops, np.random.default_rng(1), AugmentConfig(flip=0, pad=0, erase=1.0))
    assert (erased == 0).any(dim=1).sum() > 0


def test_batch_hard_triplet_by_hand():
    # 1-D features: identity 0 at 0 and 1, identity 1 at 3 and 5. Anchor 0: hardest positive 1,
    # hardest negative 3 -> max(0, 1 - 3 + 2.5) = 0.5; anchor 1: 1 - 2 + 2.5 = 1.5;
    # anchor 3: 2 - 2 + 2.5 = 2.5; anchor 5: 2 - 4 + 2.5 = 0.5. Mean 1.25.
    features = torch.tensor([[0.0], [1.0], [3.0], [5.0]])
    labels = torch.tensor([0, 0, 1, 1])
    assert float(batch_hard_triplet(features, labels, 2.5)) == pytest.approx(1.25, abs=1e-5)


def test_learning_rate_warms_up_then_steps_down():
    config = ReidTrainConfig(epochs=100, lr=1.0, warmup_epochs=10, decay_at=(0.5, 0.8))
    assert config.lr_at(0) == pytest.approx(0.1)
    assert config.lr_at(5) == pytest.approx(0.55)
    assert config.lr_at(20) == 1.0 and config.lr_at(60) == pytest.approx(0.1)
    assert config.lr_at(90) == pytest.approx(0.01)
    assert ReidTrainConfig(objective="paper").k == 2
    with pytest.raises(PolyceptaError, match="unknown objective"):
        ReidTrainConfig(objective="arcface")


def test_backbone_file_round_trip_keeps_shape_and_weights(tmp_path):
    backbone = Backbone(last_stride=1, neck=True, input_size=(64, 32)).eval()
    torch.nn.init.normal_(backbone.neck.running_mean)
    path = save_backbone_file(tmp_path / "b.pt", backbone, {"note": "test"})
    loaded = load_backbone(path)
    assert loaded.input_size == (64, 32) and loaded.last_stride == 1
    assert backbone_fingerprint(loaded) == backbone_fingerprint(backbone)
    assert read_backbone_file(path).metadata == {"note": "test"}
    x = torch.randn(2, 3, 64, 32)
    torch.testing.assert_close(loaded(x), backbone(x))
    assert loaded.features(x).shape[-2:] == (4, 2)  # last stride 1: 1/16 of the input
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match=r"bad\.pt"):
        read_backbone_file(tmp_path / "bad.pt")


def test_imagenet_layout_has_no_neck_and_unchanged_fingerprint():
    plain = Backbone()
    assert isinstance(plain.neck, torch.nn.Identity)
    assert not any(k.startswith("neck") for k in plain.state_dict())
    assert plain.input_size == (256, 128)


@pytest.mark.skipif(not SHIPPED_BACKBONE.is_file(), reason="no shipped backbone in this checkout")
def test_shipped_backbone_is_the_default_and_states_its_input():
    backbone = load_backbone()
    h, w = backbone.input_size
    assert backbone.metadata["validation"]["rank1"] > 0.5
    assert backbone(torch.zeros(2, 3, h, w)).shape == (2, 576)
    assert not backbone.training


def test_train_reid_end_to_end_resume_and_eval(tmp_path, imagenet_like, capsys):
    data = write_reid_folder(tmp_path / "market" / "bounding_box_train", identities=8)
    out = tmp_path / "run" / "reid.pt"
    common = [
        "train-reid", str(tmp_path / "market"), "--out", str(out), "--weights", str(imagenet_like),
        "--validation-fraction", "0.25", "--input-size", "32", "16", "--identities", "2",
        "--warmup-epochs", "1", "--no-progress",
    ]  # fmt: skip
    assert main([*common, "--epochs", "1"]) == 0
    first = out.read_bytes()
    assert main([*common, "--epochs", "2", "--resume"]) == 2  # another setting: refused
    assert "epochs" in capsys.readouterr().err
    log = [json.loads(line) for line in out.with_suffix(".log.jsonl").read_text().splitlines()]
    assert [e["epoch"] for e in log] == [1] and 0 <= log[0]["val_mAP"] <= 1
    assert out.with_suffix(".png").stat().st_size > 0
    backbone = load_backbone(out)
    assert backbone.input_size == (32, 16) and backbone.metadata["train_identities"] == 6
    assert backbone.metadata["validation_identities"] == [1, 5]
    assert backbone_fingerprint(backbone) != backbone_fingerprint(load_backbone(imagenet_like))
    assert out.read_bytes() == first

    query, gallery = tmp_path / "q", tmp_path / "g"
    images = read_reid_folder(data)
    query.mkdir()
    gallery.mkdir()
    mask = query_mask(images)
    for path, is_query in zip(images.paths, mask, strict=True):
        (query if is_query else gallery).joinpath(path.name).write_bytes(path.read_bytes())
    plot, scores = tmp_path / "cmc.png", tmp_path / "scores.json"
    argv = ["eval-reid", str(query), str(gallery), "--weights", str(out), "--no-progress"]
    assert main([*argv, "--plot", str(plot), "--json", str(scores)]) == 0
    table = capsys.readouterr().out
    assert "reid.pt" in table and "Rank-1" in table and plot.stat().st_size > 0
    result = json.loads(scores.read_text())["reid.pt"]
    assert result["input_size"] == [32, 16] and result["queries"] == 16
    assert not math.isnan(result["mAP"])


def test_paper_objective_trains_without_neck(tmp_path, imagenet_like):
    write_reid_folder(tmp_path / "m", identities=6)
    out = tmp_path / "paper.pt"
    argv = [
        "train-reid", str(tmp_path / "m"), "--out", str(out), "--weights", str(imagenet_like),
        "--objective", "paper", "--validation-fraction", "0.34", "--input-size", "32", "16",
        "--identities", "2", "--epochs", "1", "--no-progress",
    ]  # fmt: skip
    assert main(argv) == 0
    backbone = load_backbone(out)
    assert isinstance(backbone.neck, torch.nn.Identity)
    assert backbone.metadata["train_config"]["objective"] == "paper"


class _TinyReid(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.conv = torch.nn.Conv2d(3, 8, 3, stride=2)

    def forward(self, x):
        return self.conv(x).mean((2, 3))


def _export_tiny(path, batch):
    torch.manual_seed(0)
    model = _TinyReid().eval()
    kwargs = {} if batch == 1 else {"dynamic_axes": {"images": {0: "n"}, "out": {0: "n"}}}
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            model, (torch.zeros(1, 3, 16, 8),), str(path), input_names=["images"],
            output_names=["out"], opset_version=17, dynamo=False, **kwargs,
        )  # fmt: skip
    return model


@pytest.mark.parametrize("batch", [1, "n"])
def test_onnx_reid_embedder_reads_its_size_and_runs_batch_one_models(tmp_path, batch):
    pytest.importorskip("onnxruntime")
    from polycepta.embedding.onnx_reid import OnnxReidEmbedder

    model = _export_tiny(tmp_path / "tiny.onnx", batch)
    embedder = OnnxReidEmbedder(tmp_path / "tiny.onnx", threads=1)
    assert (
        embedder.crop.size == (16, 8) and embedder.dim == 8 and embedder.batch_one == (batch == 1)
    )
    image = np.random.default_rng(0).integers(0, 255, (60, 40, 3)).astype(np.uint8)
    boxes = np.array([[0, 0, 20, 40], [10, 5, 30, 55], [0, 0, 2, 2]], dtype=float)
    emb, valid = embedder(image, boxes)
    assert valid.tolist() == [True, True, False] and (emb[2] == 0).all()
    from polycepta.embedding.crops import crop_batch

    batch_t, _ = crop_batch(image, boxes[:2], embedder.crop)
    with torch.no_grad():
        np.testing.assert_allclose(emb[:2], model(batch_t).numpy(), atol=1e-5)
    (tmp_path / "broken.onnx").write_bytes(b"nope")
    with pytest.raises(InputError, match=r"broken\.onnx"):
        OnnxReidEmbedder(tmp_path / "broken.onnx")


def test_track_runs_an_onnx_reid_cue(tmp_path, synthetic_sequence):
    pytest.importorskip("onnxruntime")
    _export_tiny(tmp_path / "tiny.onnx", 1)
    out = tmp_path / "res"
    argv = ["track", str(synthetic_sequence), "--cue", "reid", "--reid-onnx",
            str(tmp_path / "tiny.onnx"), "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    assert (out / f"{synthetic_sequence.name}.txt").stat().st_size > 0
    assert main([*argv[:3], "none", *argv[4:]]) == 2  # --reid-onnx belongs to --cue reid


def test_train_reid_runs_under_torchrun(tmp_path, imagenet_like):
    import os
    import subprocess
    import sys

    write_reid_folder(tmp_path / "m", identities=10)
    out = tmp_path / "ddp.pt"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
        "--master_port", str(29000 + os.getpid() % 1000), "-m", "polycepta.cli", "train-reid",
        str(tmp_path / "m"), "--out", str(out), "--weights", str(imagenet_like),
        "--validation-fraction", "0.2", "--input-size", "32", "16", "--identities", "4",
        "--epochs", "1", "--no-progress",
    ]  # fmt: skip
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    log = out.with_suffix(".log.jsonl").read_text().splitlines()
    assert len(log) == 1 and load_backbone(out).metadata["epochs_trained"] == 1


def test_train_reid_is_reproducible_and_resumes_exactly(tmp_path, imagenet_like, monkeypatch):
    import polycepta.train.reid_backbone as reid_backbone

    write_reid_folder(tmp_path / "m", identities=8)

    def run(out, *extra):
        argv = [
            "train-reid", str(tmp_path / "m"), "--out", str(out), "--weights", str(imagenet_like),
            "--validation-fraction", "0.25", "--input-size", "32", "16", "--identities", "3",
            "--epochs", "2", "--warmup-epochs", "1", "--no-progress", "--threads", "1", *extra,
        ]  # fmt: skip
        return main(argv)

    assert run(tmp_path / "a.pt") == 0 and run(tmp_path / "b.pt") == 0
    straight, again = (load_backbone(tmp_path / n).state_dict() for n in ("a.pt", "b.pt"))
    # A kill during epoch 2: the epoch-1 checkpoint is all that is left.
    validate, calls = reid_backbone.validate, []

    def killed_in_epoch_two(*args):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return validate(*args)

    monkeypatch.setattr(reid_backbone, "validate", killed_in_epoch_two)
    assert run(tmp_path / "c.pt") == 130
    assert load_backbone(tmp_path / "c.pt").metadata["epochs_trained"] == 1
    monkeypatch.setattr(reid_backbone, "validate", validate)
    assert run(tmp_path / "c.pt", "--resume") == 0
    resumed = load_backbone(tmp_path / "c.pt")
    assert resumed.metadata["epochs_trained"] == 2
    for name, tensor in straight.items():
        torch.testing.assert_close(again[name], tensor, rtol=0, atol=0)
        torch.testing.assert_close(resumed.state_dict()[name], tensor, rtol=0, atol=0)


def test_train_reid_resume_files_that_do_not_fit_are_one_line_errors(tmp_path):
    import dataclasses

    from polycepta.train.reid_backbone import _restore, _resume_path
    from polycepta.train.reid_config import ReidTrainConfig

    config = ReidTrainConfig()
    out = tmp_path / "b.pt"
    _resume_path(out).write_bytes(b"PK\x03\x04 not a whole archive")
    network = torch.nn.Linear(4, 3)
    optimizer = torch.optim.SGD(network.parameters(), lr=0.1)
    with pytest.raises(PolyceptaError, match="truncated or corrupt"):
        _restore(out, network, optimizer, config)
    other = torch.nn.Linear(4, 6)  # a classifier over another number of identities
    state = {"network": other.state_dict(), "config": dataclasses.asdict(config),
             "optimizer": torch.optim.SGD(other.parameters(), lr=0.1).state_dict(),
             "history": []}  # fmt: skip
    torch.save(state, _resume_path(out))
    with pytest.raises(PolyceptaError, match="saved for other training data"):
        _restore(out, network, optimizer, config)
