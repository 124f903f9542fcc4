"""Same inputs, same outputs: `polycepta track` gives byte-identical result files (cue none, and
cue polycepta with a fixed model file), `polycepta train` with one seed gives identical logs
(apart from the wall-clock "seconds" of each epoch) and identical checkpoint parameters.

A random-init backbone with small crops stands in for the real weights (patched into the
commands), so no shared file is needed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

import polycepta.embedding.embedder as embedder_module
from polycepta.appearance.checkpoint import save_checkpoint
from polycepta.appearance.model import Polycepta, PolyceptaConfig
from polycepta.cli import main
from polycepta.embedding.crops import CropConfig

SMALL_CROP = CropConfig(64, 32)


pytestmark = pytest.mark.usefixtures("restore_torch_threads")


@pytest.fixture
def random_embedder(random_backbone, monkeypatch):
    """track (the conftest's random backbone) and train (here) build a random-init backbone
    (fixed seed) with small crops."""
    real = embedder_module.make_embedder

    def make_embedder(backend="auto", weights=None, crop=None, threads=None, **kwargs):
        return real("torch", None, SMALL_CROP, threads=1, random_init=True)

    monkeypatch.setattr(embedder_module, "make_embedder", make_embedder)


def _run(argv) -> None:
    assert main([str(a) for a in argv]) == 0


def test_track_twice_gives_identical_files_cue_none(synthetic_sequence, tmp_path):
    outs = [tmp_path / f"run{i}.txt" for i in range(2)]
    for out in outs:
        _run(["track", synthetic_sequence, "--cue", "none", "--out", out, "--quiet"])
    assert outs[0].stat().st_size > 0
    assert outs[0].read_bytes() == outs[1].read_bytes()


def test_track_twice_gives_identical_files_cue_polycepta(
    synthetic_sequence, tmp_path, random_embedder
):
    torch.manual_seed(1)
    model = tmp_path / "model.pt"
    save_checkpoint(model, Polycepta(PolyceptaConfig(identity_init=False)))
    runs = []
    for i in range(2):
        out, diagnostics = tmp_path / f"run{i}.txt", tmp_path / f"matches{i}.csv"
        argv = ["track", synthetic_sequence, "--cue", "polycepta", "--model", model]
        _run([*argv, "--out", out, "--diagnostics", diagnostics, "--quiet"])
        runs.append((out.read_bytes(), diagnostics.read_bytes()))
    assert runs[0] == runs[1]
    # The appearance cue took part: stage-1 matches carry a similarity and an update gate.
    table = np.genfromtxt(tmp_path / "matches0.csv", delimiter=",", names=True)
    assert np.isfinite(table["appearance_sim"]).sum() > 20
    assert np.isfinite(table["mean_gate"]).sum() > 20


def _train(sequence: Path, out: Path, cache: Path, seed: int, epochs: int = 2) -> list[dict]:
    argv = ["train", sequence, "--out", out, "--epochs", epochs, "--seed", seed, "--crop", 64, 32]
    _run([*argv, "--cache-dir", cache, "--backend", "torch", "--quiet"])
    return [json.loads(line) for line in out.with_suffix(".log.jsonl").read_text().splitlines()]


def test_train_twice_with_one_seed_gives_identical_logs_and_parameters(
    synthetic_sequence, tmp_path, random_embedder, capsys
):
    # Separate embedding caches: the backbone runs in both, so its output is compared too.
    logs = [
        _train(synthetic_sequence, tmp_path / f"m{i}.pt", tmp_path / f"c{i}", 0) for i in (0, 1)
    ]
    assert [e["epoch"] for e in logs[0]] == [0, 1, 2]
    differing = set()
    for a, b in zip(*logs, strict=True):
        assert a.keys() == b.keys()
        differing |= {key for key in a if json.dumps(a[key]) != json.dumps(b[key])}
    with capsys.disabled():
        print(f"\ntraining logs of two same-seed runs differ in: {sorted(differing) or 'nothing'}")
    assert differing <= {"seconds"}
    for suffix, key in ((".pt", "state_dict"), (".last.pt", "model")):
        a = torch.load(tmp_path / f"m0{suffix}", weights_only=False)[key]
        b = torch.load(tmp_path / f"m1{suffix}", weights_only=False)[key]
        assert a.keys() == b.keys()
        for name in a:
            assert torch.equal(a[name], b[name]), (suffix, name)
    # The seed does decide the run.
    other = _train(synthetic_sequence, tmp_path / "s1.pt", tmp_path / "c0", 1, epochs=1)
    assert other[1]["loss_f"] != logs[0][1]["loss_f"]
