"""MobileNetV3-small: architecture, weight loading and resolution, error messages."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

import polycepta
from conftest import data_root
from polycepta.embedding import weights as weights_module
from polycepta.embedding.backbone import (
    FEATURE_DIM,
    Backbone,
    backbone_fingerprint,
    fuse_batchnorm,
    load_backbone,
    load_imagenet_backbone,
)
from polycepta.embedding.mobilenet import make_divisible
from polycepta.embedding.weights import (
    ENV_ALLOW_DOWNLOAD,
    ENV_WEIGHTS,
    FEATURES_FILE_NAME,
    TORCHVISION_FILE_NAME,
    TORCHVISION_URL,
    WeightsNotFoundError,
    require_weights,
    resolve_weights,
    weights_sha256,
)
from polycepta.structures import InputError

SHARED = data_root().parent
WEIGHTS = SHARED / "weights" / FEATURES_FILE_NAME
# From shared/weights/README.md.
WEIGHTS_SHA256 = "282d4d1d3f1887c0af9f9259f7e46133d6d7cb2a7a6110c6251a73b046de300d"
# torchvision's mobilenet_v3_small has 2,542,856 parameters; its classifier
# (576*1024 + 1024 + 1024*1000 + 1000) has 1,615,848, which leaves this for `features`.
FEATURES_PARAMETERS = 927_008

needs_weights = pytest.mark.skipif(not WEIGHTS.is_file(), reason=f"no shared weights at {WEIGHTS}")


@pytest.fixture
def empty_env(tmp_path, monkeypatch):
    """No weights anywhere: an empty user cache dir and no environment overrides."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.delenv(ENV_WEIGHTS, raising=False)
    monkeypatch.delenv(ENV_ALLOW_DOWNLOAD, raising=False)
    return tmp_path / "xdg" / "polycepta"


def fixed_input() -> torch.Tensor:
    """(2, 3, 64, 32): a ramp and a cosine pattern, no RNG involved."""
    x = torch.linspace(-2, 2, 2 * 3 * 64 * 32).reshape(2, 3, 64, 32)
    x[1] = torch.cos(x[1] * 7)
    return x


def test_architecture_matches_torchvision_counts():
    model = Backbone()
    assert sum(p.numel() for p in model.parameters()) == FEATURES_PARAMETERS
    assert len(model.state_dict()) == 240  # entries of the features-only file
    assert len(model.features) == 13  # stem, 11 inverted residuals, last 1x1 conv
    assert [make_divisible(c // 4) for c in (16, 96, 240, 120, 144, 288, 576)] == [
        8,
        24,
        64,
        32,
        40,
        72,
        144,
    ]
    assert model.features[0][1].eps == 0.001
    with torch.inference_mode():
        out = model.eval()(torch.zeros(3, 3, 33, 17))  # odd sizes work: global pool
    assert out.shape == (3, FEATURE_DIM)


@needs_weights
def test_parameter_names_are_the_files_keys():
    raw = torch.load(WEIGHTS, weights_only=True)
    assert {"features." + k[2:] for k in raw} == set(Backbone().state_dict())


def test_public_name():
    assert polycepta.load_backbone is load_backbone


def test_pretrained_output_values(pretrained):
    assert not pretrained.training
    with torch.inference_mode():
        out = pretrained(fixed_input())
    assert out.shape == (2, FEATURE_DIM) and out.dtype == torch.float32
    # Computed once with these weights (stand-alone model; it matches torchvision per README).
    expected_first = torch.tensor(
        [[-0.325158, -0.361798, 0.0, -0.373863], [-0.143664, -0.339994, 0.0, -0.334563]]
    )
    expected_300 = torch.tensor(
        [[-0.298837, 0.268804, -0.324922], [-0.360438, -0.052607, -0.316493]]
    )
    torch.testing.assert_close(out[:, :4], expected_first, atol=2e-5, rtol=0)
    torch.testing.assert_close(out[:, 300:303], expected_300, atol=2e-5, rtol=0)
    # A mean of hardswish outputs is never below hardswish's minimum, -3/8.
    assert out.min() >= -0.375
    assert out.min() < 0  # ... and it does go negative: the last activation is hardswish


def test_fused_batchnorm_gives_the_same_embeddings(pretrained):
    before = backbone_fingerprint(pretrained)
    fused = fuse_batchnorm(pretrained)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fused.modules())
    assert backbone_fingerprint(pretrained) == before  # the original is untouched
    with torch.inference_mode():
        torch.testing.assert_close(
            fused(fixed_input()), pretrained(fixed_input()), atol=1e-4, rtol=0
        )


def test_batchnorm_statistics_loaded(pretrained):
    state = pretrained.state_dict()
    assert state["features.0.1.running_mean"].abs().sum() > 0
    assert int(state["features.0.1.num_batches_tracked"]) == 699_033  # as in README
    assert not torch.allclose(state["features.12.1.running_var"], torch.ones(576))


@needs_weights
def test_sha256_of_shared_file():
    assert weights_sha256(WEIGHTS) == WEIGHTS_SHA256


@needs_weights
def test_torchvision_full_checkpoint_loads_the_same(tmp_path, pretrained):
    raw = torch.load(WEIGHTS, weights_only=True)
    full = {"features." + k[2:]: v for k, v in raw.items()}
    full["classifier.0.weight"] = torch.zeros(1024, 576)  # ignored
    full["classifier.3.bias"] = torch.zeros(1000)
    path = tmp_path / TORCHVISION_FILE_NAME
    torch.save(full, path)
    model = load_backbone(path)
    assert backbone_fingerprint(model) == backbone_fingerprint(pretrained)
    with torch.inference_mode():
        assert torch.equal(model(fixed_input()), pretrained(fixed_input()))


@needs_weights
def test_resolution_order(empty_env, tmp_path, monkeypatch):
    assert resolve_weights() is None
    cached = empty_env / TORCHVISION_FILE_NAME
    cached.parent.mkdir(parents=True)
    cached.symlink_to(WEIGHTS)
    assert resolve_weights() == cached
    preferred = empty_env / FEATURES_FILE_NAME
    preferred.symlink_to(WEIGHTS)
    assert resolve_weights() == preferred  # the features file comes first in the cache dir
    from_env = tmp_path / "env.pt"
    from_env.symlink_to(WEIGHTS)
    monkeypatch.setenv(ENV_WEIGHTS, str(from_env))
    assert resolve_weights() == from_env
    explicit = tmp_path / "explicit.pt"
    explicit.symlink_to(WEIGHTS)
    assert resolve_weights(explicit) == explicit


def test_missing_weights_message_lists_every_place(empty_env):
    with pytest.raises(WeightsNotFoundError) as info:
        load_imagenet_backbone()
    message = str(info.value)
    for needle in (
        ENV_WEIGHTS,
        str(empty_env / FEATURES_FILE_NAME),
        str(empty_env / TORCHVISION_FILE_NAME),
        TORCHVISION_URL,
        ENV_ALLOW_DOWNLOAD,
    ):
        assert needle in message
    assert isinstance(info.value, polycepta.PolyceptaError)


def test_explicit_missing_path_is_an_error(empty_env, tmp_path, monkeypatch):
    with pytest.raises(WeightsNotFoundError, match=r"nowhere\.pt.*weights argument"):
        require_weights(tmp_path / "nowhere.pt")
    monkeypatch.setenv(ENV_WEIGHTS, str(tmp_path / "gone.pt"))
    with pytest.raises(WeightsNotFoundError, match=f"gone.pt.*{ENV_WEIGHTS}"):
        resolve_weights()


def test_download_only_when_allowed(empty_env, monkeypatch):
    calls = []

    def fake_download(url, dst, hash_prefix=None, progress=True):
        calls.append((url, Path(dst), hash_prefix))
        torch.save(Backbone().state_dict(), dst)

    monkeypatch.setattr(weights_module.torch.hub, "download_url_to_file", fake_download)
    assert resolve_weights() is None and not calls
    path = resolve_weights(allow_download=True)
    assert calls == [(TORCHVISION_URL, empty_env / TORCHVISION_FILE_NAME, "047dcff4")]
    assert path == empty_env / TORCHVISION_FILE_NAME
    path.unlink()
    monkeypatch.setenv(ENV_ALLOW_DOWNLOAD, "1")
    assert load_imagenet_backbone() is not None and len(calls) == 2


def test_failed_download_is_reported(empty_env, monkeypatch):
    def offline(url, dst, hash_prefix=None, progress=True):
        raise OSError("network is unreachable")

    monkeypatch.setattr(weights_module.torch.hub, "download_url_to_file", offline)
    with pytest.raises(WeightsNotFoundError, match=r"unreachable.*by hand"):
        load_imagenet_backbone(allow_download=True)


def test_wrong_keys(tmp_path):
    path = tmp_path / "other.pt"
    torch.save({"conv.weight": torch.zeros(3)}, path)
    with pytest.raises(InputError, match=r"other.pt: .*240 missing keys.*1 unexpected keys"):
        load_backbone(path)


def test_wrong_shape(tmp_path):
    state = Backbone().state_dict()
    state["features.0.0.weight"] = torch.zeros(8, 3, 3, 3)
    path = tmp_path / "shape.pt"
    torch.save(state, path)
    with pytest.raises(InputError, match=r"features.0.0.weight: \(8, 3, 3, 3\) instead of"):
        load_backbone(path)


@needs_weights
def test_corrupt_file(tmp_path):
    path = tmp_path / "truncated.pt"
    path.write_bytes(WEIGHTS.read_bytes()[:100_000])
    with pytest.raises(InputError, match=r"truncated\.pt: .*corrupt or truncated"):
        load_backbone(path)


def test_not_a_state_dict(tmp_path):
    path = tmp_path / "tensor.pt"
    torch.save(torch.zeros(3), path)
    with pytest.raises(InputError, match="not a state dict"):
        load_backbone(path)


def test_random_init_is_deterministic_and_leaves_global_rng(empty_env):
    torch.manual_seed(123)
    expected_next = torch.rand(3)
    torch.manual_seed(123)
    a = load_backbone(random_init=True)
    assert torch.equal(torch.rand(3), expected_next)
    b = load_backbone(random_init=True)
    c = load_backbone(random_init=True, seed=1)
    assert backbone_fingerprint(a) == backbone_fingerprint(b) != backbone_fingerprint(c)
    assert not a.training
