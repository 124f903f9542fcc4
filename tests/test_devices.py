"""--device: CPU by default, ``cuda`` refused with one line where there is no GPU (torch or
onnxruntime), before anything is loaded; the embedder on ``cpu`` is the one CI measures."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from polycepta import devices
from polycepta.cli import main
from polycepta.embedding import embedder as embedder_module
from polycepta.embedding.backbone import load_backbone
from polycepta.embedding.crops import CropConfig
from polycepta.embedding.embedder import TorchEmbedder, make_embedder
from polycepta.structures import PolyceptaError


@pytest.fixture
def no_gpu(monkeypatch):
    """A machine where torch sees no GPU (this one, and any CI runner with one)."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)


def test_cpu_and_auto_without_a_gpu_are_the_cpu(no_gpu):
    assert devices.resolve_device("cpu") == torch.device("cpu")
    assert devices.resolve_device("auto") == torch.device("cpu")
    assert devices.resolve_device(torch.device("cpu")) == torch.device("cpu")


@pytest.mark.parametrize("name", ["cuda", "cuda:0", "CUDA"])
def test_cuda_without_a_gpu_is_refused_in_one_line(no_gpu, name):
    with pytest.raises(PolyceptaError, match=r"no CUDA GPU.*use --device cpu") as caught:
        devices.resolve_device(name)
    assert "\n" not in str(caught.value)


def test_an_unknown_device_is_refused():
    with pytest.raises(PolyceptaError, match="unknown device 'tpu'"):
        devices.resolve_device("tpu")


def test_onnxruntime_without_its_cuda_provider_is_refused(monkeypatch):
    monkeypatch.setattr(devices, "onnx_cuda_available", lambda: False)
    assert devices.onnx_providers(torch.device("cpu")) == ["CPUExecutionProvider"]
    with pytest.raises(PolyceptaError, match="onnxruntime-gpu"):
        devices.onnx_providers(torch.device("cuda"))


def test_make_embedder_refuses_a_missing_gpu_before_loading_weights(no_gpu, monkeypatch):
    def never(*args, **kwargs):
        raise AssertionError("the backbone was loaded before the device was checked")

    monkeypatch.setattr(embedder_module, "load_backbone", never)
    with pytest.raises(PolyceptaError, match="no CUDA GPU"):
        make_embedder("torch", device="cuda")


def test_auto_without_a_gpu_embeds_as_the_cpu(no_gpu, restore_torch_threads):
    backbone = load_backbone(random_init=True)
    crop = CropConfig(64, 32)
    image = np.random.default_rng(0).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    boxes = np.array([[10.0, 10.0, 50.0, 100.0], [60.0, 5.0, 120.0, 110.0]])
    a, valid_a = TorchEmbedder(backbone, crop, threads=1)(image, boxes)
    b, valid_b = TorchEmbedder(backbone, crop, threads=1, device="auto")(image, boxes)
    assert valid_a.all() and valid_b.all()
    assert b.shape == (2, 576) and np.abs(b).sum() > 0
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    "argv",
    [
        ["train-reid", "nowhere", "--out", "x.pt", "--device", "cuda"],
        ["train", "nowhere", "--out", "x.pt", "--device", "cuda"],
    ],
)
def test_commands_refuse_cuda_without_a_gpu_before_reading_data(no_gpu, argv, capsys, tmp_path):
    argv = [a if a != "x.pt" else str(tmp_path / "x.pt") for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "no CUDA GPU" in err and len(err.splitlines()) == 1, err
