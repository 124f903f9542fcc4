"""Interrupted work: a training run SIGKILLed mid-epoch resumes to the uninterrupted result; a
kill or a failed rename while a checkpoint or an embedding cache is written leaves the previous
version readable; truncated files are reported as such, with their path.

Training runs in real subprocesses (`polycepta train`, a random-init backbone with small crops
patched in, so that no weights are needed); a test-only hook slows each optimiser step and
counts steps in a file, so that the kill lands inside epoch 2.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from helpers.objects import fake_objects
from polycepta.appearance.checkpoint import (
    CheckpointError,
    load_polycepta,
    read_checkpoint,
    save_checkpoint,
)
from polycepta.appearance.model import Polycepta, PolyceptaConfig
from polycepta.embedding.cache import CacheError, CorruptCacheError, build_cache, load_cache
from polycepta.embedding.crops import CropConfig
from polycepta.structures import BoxTable, Sequence, SequenceInfo
from polycepta.train.loop import TrainConfig, train_polycepta

WAIT_SECONDS = 180  # for a subprocess to reach a point; only hit when something hangs
POLL_SECONDS = 0.005
STEP_SECONDS = "0.1"  # sleep after each optimiser step of the run that gets killed
EPOCHS = 2  # killed in epoch 2, resumed from epoch 1's checkpoint

# `polycepta train` with a random-init backbone and no loss plot; with POLYCEPTA_TEST_PROGRESS
# set, every optimiser step writes the running step count there and then sleeps.
TRAIN_WORKER = r"""
import os, sys, time
from pathlib import Path
import torch
torch.set_num_threads(1)
import polycepta.embedding.embedder as embedder_module
import polycepta.train.loop as loop

real_make_embedder = embedder_module.make_embedder

def random_embedder(backend="auto", weights=None, crop=None, threads=None, **kwargs):
    return real_make_embedder("torch", None, crop, threads=1, random_init=True)

embedder_module.make_embedder = random_embedder
loop.plot_losses = lambda *args: None  # seconds of matplotlib per epoch; no state in it
progress = os.environ.get("POLYCEPTA_TEST_PROGRESS")
if progress:
    real_optimise, steps = loop._optimise, [0]

    def counted(*args, **kwargs):
        real_optimise(*args, **kwargs)
        steps[0] += 1
        Path(progress).write_text(str(steps[0]))
        time.sleep(float(os.environ["POLYCEPTA_TEST_STEP_SECONDS"]))

    loop._optimise = counted
from polycepta.cli import main
sys.exit(main(sys.argv[1:]))
"""

# Writes a checkpoint and an embedding cache in a loop, version i holding the value i
# everywhere; prints i after both are written.
WRITER_WORKER = r"""
import sys
from pathlib import Path
import numpy as np
import torch
torch.set_num_threads(1)
sys.path.insert(0, sys.argv[2])
from test_interrupts import ConstantEmbedder, cache_sequence, blank_image
from polycepta.appearance.checkpoint import save_checkpoint
from polycepta.appearance.model import Polycepta
from polycepta.embedding.cache import build_cache

folder = Path(sys.argv[1])
model, sequence = Polycepta(), cache_sequence(folder)
version = 0
while True:
    version += 1
    with torch.no_grad():
        for p in model.parameters():
            p.fill_(version)
    save_checkpoint(folder / "model.pt", model, version=version)
    build_cache(sequence, ConstantEmbedder(version), folder / "cache", rebuild=True,
                progress=False, read_image=blank_image)
    print(version, flush=True)
"""


def _env(**extra) -> dict:
    return {**os.environ, "OMP_NUM_THREADS": "1", **extra}


def _wait_for(condition, process: subprocess.Popen, what: str):
    deadline = time.monotonic() + WAIT_SECONDS
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        if process.poll() is not None:
            pytest.fail(f"the subprocess ended (exit {process.returncode}) before {what}")
        time.sleep(POLL_SECONDS)
    process.kill()
    pytest.fail(f"timed out waiting for {what}")


def _log(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def _without_seconds(log: list[dict]) -> list[dict]:
    return [{k: v for k, v in entry.items() if k != "seconds"} for entry in log]


def _train_argv(sequence: Path, out: Path, cache: Path, *extra) -> list[str]:
    args = ["train", sequence, "--out", out, "--epochs", EPOCHS, "--window", "1"]
    args += ["--crop", "64", "32", "--cache-dir", cache, "--backend", "torch", "--quiet"]
    return [sys.executable, "-c", TRAIN_WORKER, *map(str, args), *extra]


def _read_count(path: Path) -> int:
    try:
        return int(path.read_text())
    except (FileNotFoundError, ValueError):  # not yet written, or caught mid-write
        return 0


def test_sigkill_mid_epoch_then_resume_equals_the_uninterrupted_run(synthetic_sequence, tmp_path):
    full_out, full_err = tmp_path / "full" / "model.pt", tmp_path / "full.err"
    with full_err.open("w") as err:  # a file, not a pipe nobody reads while it runs
        full = subprocess.Popen(
            _train_argv(synthetic_sequence, full_out, tmp_path / "cache-full"),
            env=_env(),
            stdout=subprocess.DEVNULL,
            stderr=err,
        )
    out, progress = tmp_path / "part" / "model.pt", tmp_path / "steps"
    last, log = out.with_suffix(".last.pt"), out.with_suffix(".log.jsonl")
    killed = subprocess.Popen(
        _train_argv(synthetic_sequence, out, tmp_path / "cache"),
        env=_env(POLYCEPTA_TEST_PROGRESS=str(progress), POLYCEPTA_TEST_STEP_SECONDS=STEP_SECONDS),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        # The first epoch's checkpoint is there; then wait until epoch 2 has taken 2 steps.
        _wait_for(lambda: last.is_file() and len(_log(log)) >= 2, killed, "epoch 1's checkpoint")
        steps_epoch_1 = _log(log)[1]["steps"]  # one optimiser step per step with --window 1
        _wait_for(lambda: _read_count(progress) >= steps_epoch_1 + 2, killed, "epoch 2")
        killed.send_signal(signal.SIGKILL)
    finally:
        killed.kill()
        killed.wait()
    assert killed.returncode == -signal.SIGKILL
    assert torch.load(last, weights_only=False)["epoch"] == 1
    assert [e["epoch"] for e in _log(log)] == [0, 1]

    resumed = subprocess.run(
        _train_argv(synthetic_sequence, out, tmp_path / "cache", "--resume"),
        env=_env(),
        capture_output=True,
        text=True,
        timeout=WAIT_SECONDS,
    )
    assert resumed.returncode == 0, resumed.stderr
    assert full.wait(timeout=WAIT_SECONDS) == 0, full_err.read_text()

    assert _without_seconds(_log(log)) == _without_seconds(_log(full_out.with_suffix(".log.jsonl")))
    for name in (".pt", ".last.pt"):
        a = torch.load(full_out.with_suffix(name), weights_only=False)
        b = torch.load(out.with_suffix(name), weights_only=False)
        key = "state_dict" if name == ".pt" else "model"
        assert a[key].keys() == b[key].keys()
        for param in a[key]:
            assert torch.equal(a[key][param], b[key][param]), (name, param)
    assert torch.load(out.with_suffix(".last.pt"), weights_only=False)["epoch"] == EPOCHS


# --------------------------------------------------------------------------- atomic writes

CACHE_FRAMES, CACHE_BOXES_PER_FRAME = 10, 300  # a 7 MB file: its write takes a while


class ConstantEmbedder:
    """Every box's embedding is ``value`` everywhere: a file mixing two writes would show."""

    dim = 576
    crop = CropConfig(16, 8)
    fingerprint = "constant"  # the same file for every value

    def __init__(self, value: float):
        self.value = value

    def __call__(self, image, boxes):
        return np.full((len(boxes), self.dim), self.value, np.float32), np.ones(len(boxes), bool)


def blank_image(path) -> np.ndarray:
    return np.zeros((64, 64, 3), np.uint8)


def cache_sequence(folder: Path) -> Sequence:
    """A sequence with many ground-truth boxes and no images (see ``blank_image``)."""
    n = CACHE_FRAMES * CACHE_BOXES_PER_FRAME
    frame = np.repeat(np.arange(1, CACHE_FRAMES + 1), CACHE_BOXES_PER_FRAME)
    track_id = np.tile(np.arange(1, CACHE_BOXES_PER_FRAME + 1), CACHE_FRAMES)
    box = np.tile([[1.0, 1.0, 30.0, 60.0]], (n, 1))
    gt = BoxTable(frame, track_id, box, np.ones(n), np.ones(n), np.ones(n))
    info = SequenceInfo("KILL", 25.0, CACHE_FRAMES, 64, 64, image_dir=folder)
    return Sequence(info=info, root=folder, gt=gt)


def _tmp_files(folder: Path, target: str) -> list[Path]:
    """Temporary files of an atomic write in progress ('.<name>.*.tmp')."""
    try:
        return [p for p in folder.iterdir() if p.name.startswith(f".{target}")]
    except FileNotFoundError:
        return []


KILL_ATTEMPTS = 3  # the kill almost always lands inside the write; retry when it did not


def _kill_during_a_write(folder: Path, target: str) -> bool:
    """Start the writer, SIGKILL it while a ``target`` temporary file exists; True when that
    file is still there afterwards (the kill landed inside the write)."""
    where = folder if target == "checkpoint" else folder / "cache"
    prefix = "model.pt" if target == "checkpoint" else "KILL_"
    tests_dir = Path(__file__).resolve().parent
    writer = subprocess.Popen(
        [sys.executable, "-c", WRITER_WORKER, str(folder), str(tests_dir)],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        assert writer.stdout.readline().strip() == "1"  # both files exist from here on
        _wait_for(lambda: _tmp_files(where, prefix), writer, f"a {target} write in progress")
        writer.send_signal(signal.SIGKILL)
    finally:
        writer.kill()
        writer.wait()
        writer.stdout.close()
    return bool(_tmp_files(where, prefix))


@pytest.mark.parametrize("target", ["checkpoint", "cache"])
def test_sigkill_during_a_write_leaves_the_previous_version(target, tmp_path):
    for attempt in range(KILL_ATTEMPTS):
        folder = tmp_path / str(attempt)
        if _kill_during_a_write(folder, target):
            break
    else:
        pytest.fail(f"no kill landed inside a {target} write in {KILL_ATTEMPTS} attempts")
    # The file itself is one whole version, the last one completed.
    payload = read_checkpoint(folder / "model.pt", kind="polycepta")
    version = payload["metadata"]["version"]
    assert version >= 1
    for name, _ in Polycepta().named_parameters():  # buffers (the HiPPO matrix) stay fixed
        assert torch.all(payload["state_dict"][name] == version), name
    cached = load_cache(cache_sequence(folder), ConstantEmbedder(0), folder / "cache")
    values = np.unique(cached.gt.embedding)
    # The checkpoint of a version is written before its cache.
    expected = version - 1 if target == "cache" else version
    assert values.tolist() == [expected], (values, version)


def test_failed_rename_leaves_the_previous_checkpoint_and_cache(tmp_path, monkeypatch):
    model = Polycepta()
    save_checkpoint(tmp_path / "model.pt", model, version=1)
    sequence = cache_sequence(tmp_path)
    build_cache(sequence, ConstantEmbedder(1.0), tmp_path / "cache", read_image=blank_image)

    def no_space(src, dst):
        raise OSError(28, "No space left on device")

    with monkeypatch.context() as patch:
        patch.setattr(os, "replace", no_space)
        with torch.no_grad():
            for p in model.parameters():
                p.fill_(2.0)
        with pytest.raises(OSError, match="No space"):
            save_checkpoint(tmp_path / "model.pt", model, version=2)
        with pytest.raises(CacheError, match="cannot write embedding cache"):
            build_cache(
                sequence,
                ConstantEmbedder(2.0),
                tmp_path / "cache",
                rebuild=True,
                progress=False,
                read_image=blank_image,
            )
    _, meta = load_polycepta(tmp_path / "model.pt")
    assert meta["version"] == 1
    assert (load_cache(sequence, ConstantEmbedder(0), tmp_path / "cache").gt.embedding == 1).all()
    # The temporary files were removed.
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == [
        next((tmp_path / "cache").iterdir()).name,
        "model.pt",
    ]


# --------------------------------------------------------------------------- truncated files


def _train(out: Path, epochs: int, objects: int = 12, resume: bool = False):
    torch.manual_seed(0)
    model = Polycepta(PolyceptaConfig(identity_init=False))
    config = TrainConfig(epochs=epochs, batch_size=4, sampler="lockstep")
    train_objects, val = fake_objects(objects, 12, d=576), fake_objects(4, 12, d=576, seed=5)
    return train_polycepta(model, train_objects, val, config, out, resume=resume, progress=False)


def test_truncated_or_foreign_resume_checkpoint_is_reported(tmp_path):
    out = tmp_path / "m.pt"
    _train(out, epochs=1)
    last = out.with_suffix(".last.pt")
    data = last.read_bytes()
    last.write_bytes(data[: len(data) // 3])
    with pytest.raises(CheckpointError, match="truncated or corrupt") as raised:
        _train(out, epochs=2, resume=True)
    assert str(last) in str(raised.value)
    last.write_bytes(data)
    with pytest.raises(CheckpointError, match="other training data") as raised:
        _train(out, epochs=2, objects=16, resume=True)
    torch.save({"epoch": 1}, last)
    with pytest.raises(CheckpointError, match="not a training state"):
        _train(out, epochs=2, resume=True)


def test_truncated_model_checkpoint_and_cache_are_reported(tmp_path):
    save_checkpoint(tmp_path / "model.pt", Polycepta())
    data = (tmp_path / "model.pt").read_bytes()
    (tmp_path / "model.pt").write_bytes(data[: len(data) - 100])
    with pytest.raises(CheckpointError, match="truncated or corrupt") as raised:
        load_polycepta(tmp_path / "model.pt")
    assert str(tmp_path / "model.pt") in str(raised.value)

    sequence = cache_sequence(tmp_path)
    cached = build_cache(sequence, ConstantEmbedder(1.0), tmp_path, read_image=blank_image)
    data = cached.path.read_bytes()
    cached.path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CorruptCacheError, match="truncated/corrupt") as raised:
        load_cache(sequence, ConstantEmbedder(1.0), tmp_path)
    assert str(cached.path) in str(raised.value)
