"""Training: samplers, losses against hand computations, reproducibility, resume, DDP."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from helpers.objects import fake_objects
from polycepta.appearance.checkpoint import CheckpointError, load_polycepta, read_checkpoint
from polycepta.appearance.model import Polycepta, PolyceptaConfig
from polycepta.train.loop import TrainConfig, train_polycepta
from polycepta.train.losses import (
    LossBalancer,
    contrastive_loss,
    orthogonality_loss,
    prediction_loss,
)
from polycepta.train.sampler import CopresentSampler, LockstepSampler


def test_lockstep_batches_hold_distinct_objects_and_next_appearances():
    objects = fake_objects(10, 6, d=4)
    sampler = LockstepSampler(objects, batch_size=4)
    seen_pairs = {}
    for batch in sampler.epoch(np.random.default_rng(0)):
        assert len(set(batch.object_index.tolist())) == len(batch.object_index)
        for i, x, t in zip(batch.object_index, batch.x, batch.target, strict=True):
            emb = objects[i].embeddings
            j = int(np.flatnonzero((emb == x).all(axis=1))[0])
            np.testing.assert_array_equal(t, emb[j + 1])  # the next appearance
            seen_pairs.setdefault(int(i), []).append(j)
    # Every object is used once, from its first appearance to its last pair, in order.
    assert sorted(seen_pairs) == list(range(10))
    assert all(v == list(range(5)) for v in seen_pairs.values())


def test_copresent_batches_share_scene_and_frame():
    objects = fake_objects(9, 8, d=4, scenes=2)
    for batch in CopresentSampler(objects).epoch(np.random.default_rng(1)):
        scenes = {objects[i].scene for i in batch.object_index}
        assert len(scenes) == 1 and len(batch.object_index) >= 2
        frames = set()
        for i, x in zip(batch.object_index, batch.x, strict=True):
            j = int(np.flatnonzero((objects[i].embeddings == x).all(axis=1))[0])
            frames.add(int(objects[i].frames[j]))
        assert len(frames) == 1


def test_contrastive_loss_by_hand():
    est = torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    tgt = torch.tensor([[1.0, 1.0], [0.0, 1.0]])
    c = 1 / math.sqrt(2)
    sims = np.array([[c, 0.0], [c, 1.0]]) / 0.5
    want = -np.mean(
        [sims[0, 0] - np.log(np.exp(sims[0]).sum()), sims[1, 1] - np.log(np.exp(sims[1]).sum())]
    )
    assert contrastive_loss(est, tgt, 0.5).item() == pytest.approx(want, rel=1e-6)


def test_orthogonality_loss_by_hand():
    h = torch.tensor([[1.0, 0.0], [1.0, 1.0], [0.0, 2.0]])
    # Off-diagonal H H^T: (1,2)=1, (1,3)=0, (2,3)=2, each twice; tau_h = 2.
    want = math.sqrt(2 * (0.5**2 + 0 + 1.0**2)) / 3
    assert orthogonality_loss(h, 2.0).item() == pytest.approx(want)


def test_balancer_follows_an_exponential_moving_average():
    b = LossBalancer(alpha=0.5, eps=0.0)
    assert b(torch.tensor(2.0), torch.tensor(4.0)).item() == pytest.approx(2.0)
    total = b(torch.tensor(4.0), torch.tensor(4.0))
    assert b.mu_f == pytest.approx(3.0) and b.mu_orth == pytest.approx(4.0)
    assert total.item() == pytest.approx(4 / 3 + 1)


def test_prediction_loss_hand_values():
    # cos((1, 0), (1, 1)) = 1/sqrt(2); cos((0, 2), (0, 5)) = 1: mean of 1 - cos.
    est = torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    tgt = torch.tensor([[1.0, 1.0], [0.0, 5.0]])
    assert prediction_loss(est, tgt).item() == pytest.approx((1 - 1 / math.sqrt(2)) / 2)


def test_balancer_weights_the_prediction_term():
    b = LossBalancer(alpha=0.5, eps=0.0)
    # First call: every mu equals its loss, so each balanced term is 1; L_p counts 3 times.
    total = b(torch.tensor(2.0), None, torch.tensor(0.1), pred_weight=3.0)
    assert total.item() == pytest.approx(1 + 3)
    total = b(torch.tensor(2.0), None, torch.tensor(0.3), pred_weight=3.0)
    assert b.mu_pred == pytest.approx(0.2) and total.item() == pytest.approx(1 + 3 * 1.5)


def _train(tmp_path, name, epochs=2, **kw):
    torch.manual_seed(0)
    model = Polycepta(PolyceptaConfig(identity_init=False))
    config = TrainConfig(epochs=epochs, batch_size=8, **kw)
    hist = train_polycepta(
        model,
        fake_objects(16, 20),
        fake_objects(8, 20, seed=9),
        config,
        tmp_path / name,
        progress=False,
    )
    return model, hist


def test_training_lowers_the_loss_and_writes_artifacts(tmp_path):
    _model, hist = _train(tmp_path, "m.pt", epochs=3, sampler="lockstep")
    assert hist[-1].loss_f < hist[1].loss_f
    for suffix in (".pt", ".last.pt", ".log.jsonl", ".loss.png"):
        assert (tmp_path / f"m{suffix}").is_file()
    lines = (tmp_path / "m.log.jsonl").read_text().splitlines()
    assert [json.loads(x)["epoch"] for x in lines] == [0, 1, 2, 3]
    _loaded, meta = load_polycepta(tmp_path / "m.pt")
    best = max(hist, key=lambda e: e.score)
    assert meta["best_epoch"] == best.epoch
    assert set(meta["baselines"]) == {"raw", "ema"}


def test_same_seed_same_model_and_log(tmp_path):
    a, _ = _train(tmp_path, "a.pt")
    b, _ = _train(tmp_path, "b.pt")
    for (name, pa), pb in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert torch.equal(pa, pb), name
    strip = [
        {k: v for k, v in json.loads(line).items() if k != "seconds"}
        for line in (tmp_path / "a.log.jsonl").read_text().splitlines()
    ]
    strip_b = [
        {k: v for k, v in json.loads(line).items() if k != "seconds"}
        for line in (tmp_path / "b.log.jsonl").read_text().splitlines()
    ]
    assert strip == strip_b


def test_resume_after_interruption_equals_uninterrupted(tmp_path):
    full, _ = _train(tmp_path, "full.pt", epochs=3)
    _train(tmp_path, "part.pt", epochs=2)  # "killed" after epoch 2
    torch.manual_seed(123)  # resuming must not depend on the process's state
    resumed = Polycepta(PolyceptaConfig(identity_init=False))
    train_polycepta(
        resumed,
        fake_objects(16, 20),
        fake_objects(8, 20, seed=9),
        TrainConfig(epochs=3, batch_size=8),
        tmp_path / "part.pt",
        resume=True,
        progress=False,
    )
    for pa, pb in zip(full.state_dict().values(), resumed.state_dict().values(), strict=True):
        torch.testing.assert_close(pa, pb)


def test_resume_refuses_other_settings(tmp_path):
    """The optimizer's saved learning rate would win over a new --lr, and the checkpoint would
    record settings it was not trained with: resuming takes the same settings, more epochs."""
    from polycepta.appearance.checkpoint import CheckpointError

    _train(tmp_path, "part.pt", epochs=1)

    def resume(**changes):
        config = TrainConfig(**{"epochs": 2, "batch_size": 8, **changes})
        model = Polycepta(PolyceptaConfig(identity_init=False))
        objects, val = fake_objects(16, 20), fake_objects(8, 20, seed=9)
        return train_polycepta(
            model, objects, val, config, tmp_path / "part.pt", resume=True, progress=False
        )

    with pytest.raises(CheckpointError, match=r"other settings \(lr 0\.001 -> 0\.5, sampler"):
        resume(lr=0.5, sampler="lockstep")
    assert [e.epoch for e in resume()] == [0, 1, 2]  # the same settings, one epoch more


def test_truncated_checkpoint_is_reported(tmp_path):
    _train(tmp_path, "m.pt", epochs=1)
    data = (tmp_path / "m.pt").read_bytes()
    (tmp_path / "bad.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        read_checkpoint(tmp_path / "bad.pt")
    (tmp_path / "other.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError):
        load_polycepta(tmp_path / "other.pt")


@pytest.mark.parametrize("sampler", ["lockstep", "copresent"])
def test_ddp_with_two_processes_equals_one(tmp_path, sampler):
    worker = Path(__file__).with_name("ddp_train_worker.py")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    single = tmp_path / "single"
    single.mkdir()
    subprocess.run([sys.executable, str(worker), str(single), sampler], check=True, env=env)
    multi = tmp_path / "multi"
    multi.mkdir()
    subprocess.run(
        [
            sys.executable,
            "-m",
            "torch.distributed.run",
            "--nproc_per_node",
            "2",
            "--master_port",
            str(29500 + os.getpid() % 1000),
            str(worker),
            str(multi),
            sampler,
        ],
        check=True,
        env=env,
        capture_output=True,
    )
    a = torch.load(single / "final.pt")
    b = torch.load(multi / "final.pt")
    for name in a:
        torch.testing.assert_close(a[name], b[name], atol=2e-5, rtol=1e-4, msg=name)


def test_reid_head_without_validation_keeps_its_last_epoch_and_honours_symmetric(
    tmp_path, monkeypatch, capsys
):
    import polycepta.train.reid as reid_training
    from polycepta.appearance.checkpoint import read_checkpoint
    from polycepta.appearance.reid import ReidHead
    from polycepta.cli import main

    seen = []
    loss = reid_training.contrastive_loss

    def recording_loss(*args, symmetric=False):
        seen.append(symmetric)
        return loss(*args, symmetric=symmetric)

    monkeypatch.setattr(reid_training, "contrastive_loss", recording_loss)
    config = TrainConfig(epochs=2, batch_size=8, symmetric_loss=True)
    out = tmp_path / "reid.pt"
    history = reid_training.train_reid(
        ReidHead(), fake_objects(8, 10), [], config, out, progress=False
    )
    assert [e.epoch for e in history] == [0, 1, 2] and seen and all(seen)
    assert read_checkpoint(out)["metadata"]["best_epoch"] == 2  # nothing to select by: the last
    assert main(["train", str(tmp_path), "--model", "reid", "--resume", "--quiet"]) == 2
    assert "--resume continues a Polycepta run" in capsys.readouterr().err


@pytest.mark.parametrize("validation", ["none", "alone"])
def test_without_a_usable_validation_score_the_last_epoch_is_kept(tmp_path, validation):
    """No split (score 0 every epoch) or validation objects never co-present (NaN score):
    nothing to select by, so the checkpoint is the last epoch and says so."""
    from polycepta.data.sequences import ObjectSequence

    val = []
    if validation == "alone":  # one object per scene: no pair to score
        val = [ObjectSequence(f"alone{i}", 1, o.frames, o.embeddings)
               for i, o in enumerate(fake_objects(3, 20, seed=9))]  # fmt: skip
    torch.manual_seed(0)
    model = Polycepta(PolyceptaConfig(identity_init=False))
    config = TrainConfig(epochs=2, batch_size=8)
    out = tmp_path / "m.pt"
    train_polycepta(model, fake_objects(16, 20), val, config, out, progress=False)
    saved, meta = load_polycepta(out)
    assert meta["best_epoch"] == 2
    for name, value in model.state_dict().items():
        torch.testing.assert_close(saved.state_dict()[name], value)


def test_settings_that_leave_nothing_to_validate_or_contrast_are_refused():
    from polycepta.structures import PolyceptaError

    with pytest.raises(PolyceptaError, match="validation_gaps: one or more gaps"):
        TrainConfig(validation_gaps=())
    with pytest.raises(PolyceptaError, match="batch_size must be >= 2"):
        TrainConfig(batch_size=1)


def test_data_parallel_training_uses_gloo_even_where_a_gpu_is_visible(monkeypatch):
    """The state table and batches are CPU tensors: NCCL would refuse them."""
    import torch.distributed as dist

    from polycepta.train.distributed import World

    backends = []
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(dist, "is_initialized", lambda: False)
    monkeypatch.setattr(dist, "init_process_group", lambda backend: backends.append(backend))
    monkeypatch.setattr(dist, "get_rank", lambda: 1)
    monkeypatch.setattr(dist, "get_world_size", lambda: 2)
    assert World.current() == World(rank=1, size=2)
    assert backends == ["gloo"]


def test_the_reid_head_keeps_its_last_epoch_when_validation_cannot_score(tmp_path):
    from polycepta.appearance.checkpoint import read_checkpoint
    from polycepta.appearance.reid import ReidHead
    from polycepta.data.sequences import ObjectSequence
    from polycepta.train.reid import train_reid

    alone = [ObjectSequence(f"alone{i}", 1, o.frames, o.embeddings)
             for i, o in enumerate(fake_objects(3, 20, seed=9))]  # fmt: skip
    out = tmp_path / "head.pt"
    config = TrainConfig(epochs=2, batch_size=8)
    history = train_reid(ReidHead(), fake_objects(8, 10), alone, config, out, progress=False)
    assert all(math.isnan(e.score) for e in history)
    assert read_checkpoint(out)["metadata"]["best_epoch"] == 2
