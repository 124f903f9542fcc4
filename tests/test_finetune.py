"""Training the backbone end to end from crops (train --finetune-backbone)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from polycepta.appearance.checkpoint import (
    CheckpointError,
    load_polycepta_with_backbone,
    read_checkpoint,
)
from polycepta.appearance.model import Polycepta
from polycepta.cli import main
from polycepta.embedding.backbone import backbone_fingerprint, load_backbone, load_trained_blocks
from polycepta.embedding.crops import CropConfig, crop_pixels
from polycepta.embedding.embedder import make_embedder
from polycepta.io.frames import read_image
from polycepta.io.mot import read_seqinfo
from polycepta.structures import InputError, PolyceptaError
from polycepta.tracking.build import AppearanceOptions, build_embedder, build_tracker
from polycepta.tracking.config import TrackerConfig
from polycepta.train.dataset import DataConfig, load_training_data
from polycepta.train.finetune import (
    BackboneTraining,
    TrainableBackbone,
    appearance_crops,
    with_embeddings,
)
from polycepta.train.loop import TrainConfig, train_polycepta

CROP = CropConfig(64, 32)  # small crops keep the backbone cheap in tests


def _random_backbone():
    return load_backbone(random_init=True)


@pytest.fixture(scope="module")
def training_data(synthetic_sequence, tmp_path_factory):
    embedder = make_embedder("torch", crop=CROP, random_init=True, threads=1)
    cache = tmp_path_factory.mktemp("cache")
    data = load_training_data(
        [synthetic_sequence], embedder, DataConfig(cache_dir=cache), progress=False
    )
    folders = {r["name"]: r["path"] for r in data.sequences}
    return data, folders, embedder


def test_crops_follow_the_objects_flat_order(training_data, synthetic_sequence):
    data, folders, _ = training_data
    crops = appearance_crops(data.train, folders, CROP, progress=False)
    assert crops.shape == (sum(len(o) for o in data.train), 64, 32, 3)
    info = read_seqinfo(synthetic_sequence / "seqinfo.ini")
    # The 4th appearance of the second object is at row len(object 0) + 3.
    obj = data.train[1]
    expected, valid = crop_pixels(
        read_image(info.image_path(int(obj.frames[3]))), obj.boxes[3:4], CROP
    )
    assert valid.all()
    np.testing.assert_array_equal(crops[len(data.train[0]) + 3], expected[0])


def test_crops_of_the_untrained_backbone_reproduce_the_cache(training_data):
    data, folders, _ = training_data
    crops = appearance_crops(data.validation, folders, CROP, progress=False)
    embedded = TrainableBackbone(_random_backbone()).embed(crops)
    cached = np.concatenate([o.embeddings for o in data.validation])
    np.testing.assert_allclose(embedded, cached, atol=1e-4)
    # Starting from the frozen blocks' cached output gives the same embeddings.
    partial = TrainableBackbone(_random_backbone(), blocks=4)
    np.testing.assert_allclose(partial.embed(partial.inputs(crops)), cached, atol=1e-4)
    copies = with_embeddings(data.validation, embedded)
    assert [len(o) for o in copies] == [len(o) for o in data.validation]
    start = len(data.validation[0])
    np.testing.assert_array_equal(copies[1].embeddings, embedded[start : start + len(copies[1])])


def test_only_the_last_blocks_learn_and_batchnorm_keeps_its_statistics():
    model = TrainableBackbone(_random_backbone(), blocks=2)
    model.train()
    assert all(not m.training for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d))
    crops = np.random.default_rng(0).integers(0, 255, (3, 64, 32, 3), dtype=np.uint8)
    model(model.inputs(crops)).sum().backward()
    for index, module in enumerate(model.backbone.features):
        grads = [p.grad for p in module.parameters()]
        if index >= 11:
            assert all(g is not None and g.abs().sum() > 0 for g in grads), index
        else:
            assert all(g is None for g in grads), index
    names = model.trained_names()
    assert names and all(n.startswith(("features.11.", "features.12.")) for n in names)
    assert any("running_mean" in n for n in names)  # buffers travel with their block
    with pytest.raises(PolyceptaError, match=r"1\.\.13"):
        TrainableBackbone(_random_backbone(), blocks=14)


def test_trained_blocks_load_over_the_base_weights_with_checks():
    trained = _random_backbone()
    with torch.no_grad():
        trained.features[12][0].weight.mul_(2.0)
    state = {k: v for k, v in trained.state_dict().items() if k.startswith("features.12.")}
    rebuilt = load_trained_blocks(_random_backbone(), state, "m.pt")
    assert backbone_fingerprint(rebuilt) == backbone_fingerprint(trained)
    with pytest.raises(InputError, match="not in MobileNetV3-small"):
        load_trained_blocks(_random_backbone(), {"head.weight": torch.zeros(1)}, "m.pt")
    bad = {"features.12.0.weight": torch.zeros(3, 3)}
    with pytest.raises(InputError, match="expected"):
        load_trained_blocks(_random_backbone(), bad, "m.pt")


def _finetune(data, folders, out, epochs=1, resume=False, backbone_lr=1e-3):
    torch.manual_seed(0)
    backbone = BackboneTraining.from_crops(
        TrainableBackbone(_random_backbone(), blocks=3),
        appearance_crops(data.train, folders, CROP, progress=False),
        appearance_crops(data.validation, folders, CROP, progress=False),
        lr=backbone_lr,
    )
    model = Polycepta()
    config = TrainConfig(epochs=epochs, prediction_weight=1.0, lr=1e-3)
    history = train_polycepta(
        model,
        data.train,
        data.validation,
        config,
        out,
        {"backbone_fingerprint": backbone_fingerprint(_random_backbone())},
        resume=resume,
        progress=False,
        backbone=backbone,
    )
    return model, backbone, history


def test_end_to_end_training_changes_the_backbone_and_tracking_uses_it(
    training_data, synthetic_sequence, tmp_path
):
    data, folders, embedder = training_data
    out = tmp_path / "e2e.pt"
    _model, backbone, history = _finetune(data, folders, out, epochs=2)
    base = _random_backbone().state_dict()
    moved = [
        k for k, v in backbone.trainable.trained_state().items() if not torch.equal(v, base[k])
    ]
    assert moved, "the backbone's trained blocks did not change"
    # Every epoch reports the trained backbone's own frame-t embedding beside the estimates.
    assert set(history[-1].backbone_raw) == {"gap1", "gap30"}
    # Epoch 0 is the untouched backbone: its raw report equals the cached-embedding baseline.
    assert history[0].backbone_raw["gap1"]["similarity"] == pytest.approx(
        history[0].validation["gap1"]["similarity"], abs=1e-5
    )

    _cell, meta, state = load_polycepta_with_backbone(out)
    assert state is not None and meta["finetuned_blocks"] == 3
    options = AppearanceOptions(model=out, backend="torch", crop=CROP, random_backbone=True)
    tuned = build_embedder(options)
    assert tuned.fingerprint == meta["finetuned_fingerprint"]
    if meta["best_epoch"] == 0:
        assert tuned.fingerprint == embedder.fingerprint
    tracker = build_tracker(TrackerConfig(), options, embedder=tuned)
    image = read_image(read_seqinfo(synthetic_sequence / "seqinfo.ini").image_path(1))
    tracks = tracker.update(np.array([[10, 10, 40, 90, 0.9]]), image)
    assert len(tracks) == 1


def test_resume_needs_the_same_backbone_setting(training_data, tmp_path):
    data, folders, _ = training_data
    out = tmp_path / "r.pt"
    _finetune(data, folders, out, epochs=1)
    assert "backbone_state" in read_checkpoint(out)
    with pytest.raises(CheckpointError, match="finetune-backbone"):
        train_polycepta(
            Polycepta(),
            data.train,
            data.validation,
            TrainConfig(epochs=2),
            out,
            resume=True,
            progress=False,
        )
    with pytest.raises(CheckpointError, match=r"backbone_lr 0\.001 -> 0\.05"):
        _finetune(data, folders, out, epochs=2, resume=True, backbone_lr=0.05)
    _m, _b, history = _finetune(data, folders, out, epochs=2, resume=True)
    assert [e.epoch for e in history] == [0, 1, 2]


def test_cli_refuses_inconsistent_backbone_options(synthetic_sequence, capsys):
    assert main(["train", str(synthetic_sequence), "--finetune-blocks", "2", "--quiet"]) == 2
    assert "needs --finetune-backbone" in capsys.readouterr().err
    args = ["train", str(synthetic_sequence), "--finetune-backbone", "--model", "reid"]
    assert main(args) == 2
    assert "not with --model reid" in capsys.readouterr().err


def test_backbone_training_is_refused_under_torchrun(training_data, tmp_path, monkeypatch):
    from polycepta.train import distributed

    data, folders, _ = training_data
    monkeypatch.setattr(distributed.World, "current", classmethod(lambda cls: cls(0, 2)))
    backbone = BackboneTraining.from_crops(
        TrainableBackbone(_random_backbone(), blocks=1),
        appearance_crops(data.train[:2], folders, CROP, progress=False),
        appearance_crops(data.validation[:2], folders, CROP, progress=False),
    )
    with pytest.raises(PolyceptaError, match="torchrun"):
        train_polycepta(
            Polycepta(),
            data.train[:2],
            data.validation[:2],
            TrainConfig(epochs=1),
            tmp_path / "m.pt",
            progress=False,
            backbone=backbone,
        )


def test_a_backbone_with_a_neck_trains_on_the_features_tracking_embeds():
    """The shipped ReID backbone ends in a BNNeck: the trained blocks must feed it, as the
    embedder does, and the neck stays as shipped (not trained, not in the checkpoint)."""
    from polycepta.embedding.backbone import Backbone
    from polycepta.embedding.crops import normalise

    torch.manual_seed(0)
    backbone = Backbone(last_stride=1, neck=True, input_size=(64, 32)).eval()
    with torch.no_grad():  # a neck that is not the identity
        backbone.neck.running_mean.uniform_(-1, 1)
        backbone.neck.running_var.uniform_(0.5, 2)
        backbone.neck.weight.uniform_(0.5, 2)
    crops = np.random.default_rng(0).integers(0, 255, (3, 64, 32, 3), dtype=np.uint8)
    with torch.no_grad():
        expected = backbone(normalise(crops)).numpy()
    for blocks in (None, 2):
        model = TrainableBackbone(backbone, blocks=blocks)
        np.testing.assert_allclose(model.embed(model.inputs(crops)), expected, atol=1e-4)
    model.train()
    model(model.inputs(crops)).sum().backward()
    assert all(p.grad is None for p in backbone.neck.parameters())
    assert not any(name.startswith("neck.") for name in model.trained_names())
