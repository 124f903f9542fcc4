"""Torch and onnxruntime embedders: agreement, layouts, invalid boxes, the ONNX export cache."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from conftest import data_root
from polycepta.embedding import embedder as embedder_module
from polycepta.embedding.backbone import FEATURE_DIM, load_backbone
from polycepta.embedding.crops import CropConfig, crop_batch
from polycepta.embedding.embedder import (
    Embedder,
    OnnxEmbedder,
    TorchEmbedder,
    export_backbone_onnx,
    make_embedder,
    onnx_cache_path,
    onnxruntime_available,
)
from polycepta.embedding.weights import FEATURES_FILE_NAME
from polycepta.structures import PolyceptaError

SHARED = data_root().parent
WEIGHTS = SHARED / "weights" / FEATURES_FILE_NAME
MOT16_09 = SHARED / "data" / "MOT16" / "train" / "MOT16-09"
SMALL = CropConfig(64, 32)  # keeps the tests that do not need realistic crops fast
needs_ort = pytest.mark.skipif(not onnxruntime_available(), reason="onnxruntime not installed")


@pytest.fixture(autouse=True)
def isolated_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    return tmp_path / "xdg" / "polycepta"


@pytest.fixture(scope="module")
def small_onnx(tmp_path_factory) -> tuple[Path, torch.nn.Module]:
    """One export shared by the tests that only need some valid model: (path, its backbone)."""
    if not onnxruntime_available():
        pytest.skip("onnxruntime not installed")
    backbone = load_backbone(random_init=True, seed=3)
    folder = tmp_path_factory.mktemp("onnx")
    path = export_backbone_onnx(backbone, folder / "m.onnx", SMALL)
    assert [p.name for p in folder.iterdir()] == ["m.onnx"]  # the atomic write left no temp file
    return path, backbone


def read_rgb(path: Path) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)


def mot16_09_frame(frame: int) -> tuple[np.ndarray, np.ndarray]:
    """(image, boxes (n, 4) x1y1x2y2) of the considered pedestrians of a frame."""
    if not (MOT16_09 / "gt" / "gt.txt").is_file():
        pytest.skip(f"MOT16-09 not found at {MOT16_09}")
    gt = np.loadtxt(MOT16_09 / "gt" / "gt.txt", delimiter=",")
    rows = gt[(gt[:, 0] == frame) & (gt[:, 6] == 1) & (gt[:, 7] == 1)]
    boxes = rows[:, 2:6].copy()
    boxes[:, 2:] += boxes[:, :2]
    return read_rgb(MOT16_09 / "img1" / f"{frame:06d}.jpg"), boxes


def random_image(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    boxes = np.array([[5, 5, 60, 110], [40.5, 20.2, 90.7, 100.1], [100, 10, 158, 70]])
    return image, boxes


@needs_ort
def test_torch_and_onnx_agree_on_real_crops(pretrained):
    image, boxes = mot16_09_frame(30)
    torch_embedder = TorchEmbedder(pretrained, CropConfig(), threads=2)
    onnx_embedder = make_embedder("onnx", weights=WEIGHTS, threads=2)
    assert isinstance(onnx_embedder, OnnxEmbedder)
    a, valid_a = torch_embedder(image, boxes)
    b, valid_b = onnx_embedder(image, boxes)
    assert a.shape == (len(boxes), FEATURE_DIM) and a.dtype == np.float32
    assert np.array_equal(valid_a, valid_b) and valid_a.sum() >= 5
    assert np.abs(a - b).max() < 1e-4
    assert torch_embedder.fingerprint == onnx_embedder.fingerprint


def test_channels_last_equals_contiguous():
    backbone = load_backbone(random_init=True)
    image, boxes = random_image()
    a, _ = TorchEmbedder(backbone, SMALL, channels_last=True)(image, boxes)
    b, _ = TorchEmbedder(backbone, SMALL, channels_last=False)(image, boxes)
    np.testing.assert_allclose(a, b, atol=1e-5, rtol=0)
    assert next(backbone.parameters()).is_contiguous()  # the caller's module is not modified


def test_invalid_boxes_skip_the_network():
    backbone = load_backbone(random_init=True)
    embed = TorchEmbedder(backbone, SMALL, channels_last=False)
    image, boxes = random_image()
    boxes = np.vstack([boxes[:1], [[500, 500, 600, 600]], boxes[1:]])
    embeddings, valid = embed(image, boxes)
    assert valid.tolist() == [True, False, True, True]
    assert not embeddings[1].any()
    batch, _ = crop_batch(image, boxes[valid], SMALL)
    with torch.inference_mode():
        direct = backbone(batch).numpy()
    np.testing.assert_allclose(embeddings[valid], direct, atol=1e-5, rtol=0)


@needs_ort
def test_no_boxes(small_onnx):
    path, backbone = small_onnx
    image, _ = random_image()
    for embed in (TorchEmbedder(backbone, SMALL), OnnxEmbedder(path, SMALL)):
        embeddings, valid = embed(image, np.zeros((0, 4)))
        assert embeddings.shape == (0, FEATURE_DIM) and embeddings.dtype == np.float32
        assert valid.shape == (0,)
        assert embed.embed_crops(torch.zeros(0, 3, 64, 32)).shape == (0, FEATURE_DIM)


@needs_ort
def test_onnx_matches_torch_with_dynamic_batch(small_onnx):
    path, backbone = small_onnx
    onnx_embedder = OnnxEmbedder(path, SMALL, threads=1)
    torch_embedder = TorchEmbedder(backbone, SMALL, channels_last=False)
    for n in (1, 5):
        batch = torch.randn(n, 3, 64, 32, generator=torch.Generator().manual_seed(n))
        diff = onnx_embedder.embed_crops(batch) - torch_embedder.embed_crops(batch)
        assert np.abs(diff).max() < 1e-4


@needs_ort
def test_onnx_export_is_cached_per_weights_and_crop(isolated_cache, monkeypatch):
    exports = []
    real_export = embedder_module.export_backbone_onnx

    def counting_export(backbone, path, crop):
        exports.append(Path(path))
        return real_export(backbone, path, crop)

    monkeypatch.setattr(embedder_module, "export_backbone_onnx", counting_export)
    first = make_embedder("auto", random_init=True, crop=SMALL)
    second = make_embedder("onnx", random_init=True, crop=SMALL)
    assert isinstance(first, OnnxEmbedder) and len(exports) == 1
    assert second.onnx_path == first.onnx_path == onnx_cache_path(first.fingerprint, SMALL)
    assert first.onnx_path.parent == isolated_cache / "onnx"
    other_crop = make_embedder("onnx", random_init=True, crop=CropConfig(32, 32))
    assert len(exports) == 2 and other_crop.onnx_path != first.onnx_path
    first.onnx_path.write_bytes(b"damaged")
    repaired = make_embedder("onnx", random_init=True, crop=SMALL)
    assert len(exports) == 3 and repaired.embed_crops(torch.zeros(1, 3, 64, 32)).shape == (1, 576)


@needs_ort
def test_backend_choice_and_errors(tmp_path, small_onnx):
    assert isinstance(make_embedder("torch", random_init=True, crop=SMALL), TorchEmbedder)
    assert isinstance(make_embedder("torch", random_init=True, crop=SMALL), Embedder)
    with pytest.raises(PolyceptaError, match="unknown embedding backend 'tensorrt'"):
        make_embedder("tensorrt", random_init=True)
    with pytest.raises(PolyceptaError, match="takes 64x32 crops, not 256x128"):
        OnnxEmbedder(small_onnx[0], CropConfig())
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not onnx")
    with pytest.raises(PolyceptaError, match="cannot load ONNX model"):
        OnnxEmbedder(bad, SMALL)


def test_auto_falls_back_to_torch_when_the_export_fails(monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("exporter missing")

    monkeypatch.setattr(embedder_module, "cached_onnx_embedder", broken)
    with pytest.warns(UserWarning, match="exporter missing.*using torch"):
        embed = make_embedder("auto", random_init=True, crop=SMALL)
    assert isinstance(embed, TorchEmbedder)
    with pytest.raises(RuntimeError, match="exporter missing"):
        make_embedder("onnx", random_init=True, crop=SMALL)
