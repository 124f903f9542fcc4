"""Image + boxes -> embeddings, on torch or onnxruntime, on the CPU or a GPU: the last step
of the loading path weights -> backbone -> embedder, :func:`make_embedder`.

Every embedder follows :class:`Embedder`. Rows of invalid boxes (see
:func:`~polycepta.embedding.crops.box_pixels`) do not go through the network; their embedding
is 0 and ``valid`` is False, which is what the tracker's appearance availability reads.
"""

from __future__ import annotations

import copy
import warnings
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
import torch
from torch import nn

from polycepta.devices import DEFAULT_DEVICE, onnx_providers, resolve_device
from polycepta.embedding.backbone import (
    FEATURE_DIM,
    backbone_fingerprint,
    fuse_batchnorm,
    load_backbone,
)
from polycepta.embedding.crops import CropConfig, crop_batch
from polycepta.embedding.weights import user_cache_dir, weights_sha256
from polycepta.io.files import atomic_write
from polycepta.structures import PolyceptaError

ONNX_OPSET = 17  # HardSwish/HardSigmoid are native ops from opset 14; 17 is widely supported
_ONNX_INPUT = "crops"
_ONNX_OUTPUT = "embeddings"
_FINGERPRINT_CHARS = 16  # of the sha256 in cache file names: collisions are not a concern
_BACKENDS = ("auto", "torch", "onnx")


def onnx_session(model: str | Path | bytes, threads: int | None = None, providers=None):
    """An onnxruntime session whose threads do not spin between calls: by default they
    spin after each call, stealing the cores from the torch work (Polycepta step, tracker)
    that follows in the same frame. ``providers``: default the CPU's
    (:func:`polycepta.devices.onnx_providers` gives a GPU's)."""
    import onnxruntime as ort  # optional dependency

    options = ort.SessionOptions()
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    if threads is not None:
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
    source = model if isinstance(model, bytes) else str(model)
    return ort.InferenceSession(source, options, providers=providers or onnx_providers("cpu"))


def crop_for(backbone: nn.Module) -> CropConfig:
    """The crop a backbone's weights were trained for (its ``input_size``, default 256x128)."""
    size = getattr(backbone, "input_size", None)
    return CropConfig(*size) if size is not None else CropConfig()


@runtime_checkable
class Embedder(Protocol):
    """What the tracker and the embedding cache need from an embedder.

    Attributes:
        dim: embedding size (576).
        crop: how boxes are cropped.
        fingerprint: identifies the network weights; embedders with equal fingerprint and crop
            give interchangeable embeddings (torch and onnxruntime agree to ~1e-5).
    """

    dim: int
    crop: CropConfig
    fingerprint: str

    def __call__(self, image: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """image: (H, W, 3) uint8 RGB, boxes: (n, 4) x1,y1,x2,y2 -> ((n, dim) f32, (n,) valid)."""
        ...

    def embed_crops(self, batch: torch.Tensor) -> np.ndarray:
        """batch: (n, 3, h, w) float32 normalised crops -> (n, dim) float32."""
        ...


def embed_boxes(
    embedder: Embedder, image: np.ndarray, boxes: np.ndarray, channels_last: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Crop every box of a frame and embed the valid ones with ``embedder.embed_crops``:
    image (H, W, 3) uint8 RGB, boxes (n, 4) -> ((n, dim) float32, zero where not valid;
    (n,) bool valid)."""
    batch, valid = crop_batch(image, boxes, embedder.crop, channels_last=channels_last)
    embeddings = np.zeros((len(valid), embedder.dim), dtype=np.float32)
    if valid.any():
        # Indexing copies the batch: skip it in the common case of all boxes valid.
        kept = batch if valid.all() else batch[torch.from_numpy(valid)]
        embeddings[valid] = embedder.embed_crops(kept)
    return embeddings, valid


class TorchEmbedder:
    """The backbone run by torch, in inference mode, on the CPU or a GPU.

    Args:
        backbone: (n, 3, h, w) -> (n, 576) module, e.g. :func:`load_backbone`; it is copied, not
            modified.
        crop: crop configuration (default: the backbone's ``input_size``).
        channels_last: run in ``torch.channels_last`` memory format; results equal the
            contiguous ones up to float rounding.
        fuse_bn: fold BatchNorm into the convolutions (see :func:`fuse_batchnorm`).
        threads: torch intra-op threads. torch has one pool per process, so this sets it for the
            whole process; ``None`` leaves it as it is.
        device: ``cpu``, ``cuda[:N]`` or ``auto`` (:func:`polycepta.devices.resolve_device`);
            crops are cut on the CPU, moved there per frame, embeddings come back.
    """

    dim = FEATURE_DIM

    def __init__(
        self,
        backbone: nn.Module,
        crop: CropConfig | None = None,
        channels_last: bool = True,
        threads: int | None = None,
        fuse_bn: bool = True,
        device: str = DEFAULT_DEVICE,
    ):
        self.crop = crop or crop_for(backbone)
        self.channels_last = channels_last
        self.fingerprint = backbone_fingerprint(backbone)
        self.device = resolve_device(device)
        module = fuse_batchnorm(backbone) if fuse_bn else copy.deepcopy(backbone).eval()
        memory_format = torch.channels_last if channels_last else torch.contiguous_format
        self.module = module.to(self.device, memory_format=memory_format)
        if threads is not None:
            torch.set_num_threads(threads)

    def __call__(self, image: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """image: (H, W, 3) uint8 RGB, boxes: (n, 4) -> ((n, 576) float32, (n,) bool valid)."""
        return embed_boxes(self, image, boxes, self.channels_last)

    def embed_crops(self, batch: torch.Tensor) -> np.ndarray:
        """batch: (n, 3, h, w) float32 normalised -> (n, 576) float32."""
        if len(batch) == 0:
            return np.zeros((0, self.dim), dtype=np.float32)
        memory_format = torch.channels_last if self.channels_last else torch.contiguous_format
        with torch.inference_mode():
            batch = batch.to(self.device, non_blocking=True)
            return self.module(batch.contiguous(memory_format=memory_format)).cpu().numpy()


class OnnxEmbedder:
    """An exported backbone run by onnxruntime, on the CPU or (its CUDA provider) a GPU.

    Args:
        onnx_path: model from :func:`export_backbone_onnx` (input ``crops`` (n, 3, h, w)).
        crop: crop configuration; its size must match the exported input size.
        threads: onnxruntime intra-op threads (``None``: onnxruntime's default, all cores).
        fingerprint: weights fingerprint to report (default: sha256 of the .onnx file).
        device: ``cpu``, ``cuda[:N]`` or ``auto``; a GPU needs onnxruntime's CUDA provider.
    """

    dim = FEATURE_DIM

    def __init__(
        self,
        onnx_path: str | Path,
        crop: CropConfig,
        threads: int | None = None,
        fingerprint: str | None = None,
        device: str = DEFAULT_DEVICE,
    ):
        self.device = resolve_device(device)
        providers = onnx_providers(self.device)  # refuses a GPU onnxruntime cannot use
        try:
            self.session = onnx_session(onnx_path, threads, providers)
        except Exception as exc:  # onnxruntime raises its own, unexported exception types
            raise PolyceptaError(f"cannot load ONNX model {onnx_path}: {exc}") from exc
        shape = self.session.get_inputs()[0].shape
        if tuple(shape[2:]) != crop.size:
            raise PolyceptaError(
                f"ONNX model {onnx_path} takes {shape[2]}x{shape[3]} crops, not "
                f"{crop.height}x{crop.width}"
            )
        self.crop = crop
        self.onnx_path = Path(onnx_path)
        self.fingerprint = fingerprint or weights_sha256(onnx_path)

    def __call__(self, image: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """image: (H, W, 3) uint8 RGB, boxes: (n, 4) -> ((n, 576) float32, (n,) bool valid)."""
        return embed_boxes(self, image, boxes, channels_last=False)

    def embed_crops(self, batch: torch.Tensor) -> np.ndarray:
        """batch: (n, 3, h, w) float32 normalised -> (n, 576) float32."""
        if len(batch) == 0:
            return np.zeros((0, self.dim), dtype=np.float32)
        crops = np.ascontiguousarray(batch.numpy(), dtype=np.float32)
        return self.session.run([_ONNX_OUTPUT], {_ONNX_INPUT: crops})[0]


def export_backbone_onnx(
    backbone: nn.Module,
    path: str | Path,
    crop: CropConfig | None = None,
) -> Path:
    """Export (n, 3, h, w) -> (n, 576) to ONNX (dynamic n, opset 17), written atomically."""
    path = Path(path)
    crop = crop or crop_for(backbone)
    module = copy.deepcopy(backbone).float().eval().to(memory_format=torch.contiguous_format)
    example = torch.zeros(2, 3, crop.height, crop.width)
    with atomic_write(path) as tmp:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the legacy exporter's deprecation notice
            # The legacy (TorchScript) exporter: the dynamo one needs onnxscript.
            torch.onnx.export(
                module,
                (example,),
                str(tmp),
                input_names=[_ONNX_INPUT],
                output_names=[_ONNX_OUTPUT],
                dynamic_axes={_ONNX_INPUT: {0: "n"}, _ONNX_OUTPUT: {0: "n"}},
                opset_version=ONNX_OPSET,
                dynamo=False,
            )
    return path


def onnx_cache_path(fingerprint: str, crop: CropConfig, cache_dir: Path | None = None) -> Path:
    """Where the ONNX export of given weights and crop size is kept."""
    folder = cache_dir or user_cache_dir() / "onnx"
    name = (
        f"mobilenet_v3_small_{fingerprint[:_FINGERPRINT_CHARS]}_"
        f"{crop.height}x{crop.width}_opset{ONNX_OPSET}.onnx"
    )
    return folder / name


def cached_onnx_embedder(
    backbone: nn.Module,
    crop: CropConfig | None = None,
    threads: int | None = None,
    cache_dir: Path | None = None,
    device: str = DEFAULT_DEVICE,
) -> OnnxEmbedder:
    """An :class:`OnnxEmbedder` for ``backbone``, exporting it once into the cache."""
    crop = crop or crop_for(backbone)
    fingerprint = backbone_fingerprint(backbone)
    path = onnx_cache_path(fingerprint, crop, cache_dir)
    onnx_providers(resolve_device(device))  # a GPU onnxruntime cannot use: before any export
    if path.is_file():
        try:
            return OnnxEmbedder(path, crop, threads, fingerprint=fingerprint, device=device)
        except PolyceptaError:
            pass  # a damaged cached export: overwrite it below
    export_backbone_onnx(backbone, path, crop)
    return OnnxEmbedder(path, crop, threads, fingerprint=fingerprint, device=device)


def onnxruntime_available() -> bool:
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


def make_embedder(
    backend: str = "auto",
    weights: str | Path | None = None,
    crop: CropConfig | None = None,
    threads: int | None = None,
    allow_download: bool = False,
    *,
    random_init: bool = False,
    onnx_cache_dir: Path | None = None,
    backbone: nn.Module | None = None,
    device: str = DEFAULT_DEVICE,
) -> Embedder:
    """The embedder for a backend (``"torch"``, ``"onnx"`` or ``"auto"``) on a device (``cpu``,
    ``cuda`` or ``auto``): the one place where the loading path ends.

    ``"auto"`` is onnxruntime when it imports and can run on ``device`` (about 3-5x faster than
    torch on 2 CPU threads, see bench/bench_embedder.py), else torch; it falls back to torch
    with a warning when the export fails. The ONNX export is cached under ``onnx_cache_dir``
    (default ``<user cache dir>/onnx``), keyed by the weights' fingerprint and the crop size.
    Weights as in :func:`load_backbone` (``allow_download``: torchvision's ImageNet weights,
    downloaded when missing); ``backbone`` gives the module itself instead (e.g. one trained
    with a Polycepta model). ``crop`` defaults to the backbone's ``input_size``.
    """
    if backend not in _BACKENDS:
        raise PolyceptaError(f"unknown embedding backend {backend!r}; choose one of {_BACKENDS}")
    torch_device = resolve_device(device)  # before any loading: a missing GPU fails at once
    if backend == "onnx" and not onnxruntime_available():
        raise PolyceptaError(
            "backend 'onnx' needs onnxruntime: pip install 'polycepta[onnx]' or use --backend torch"
        )
    if backend == "onnx":
        onnx_providers(torch_device)
    if backbone is None:
        backbone = load_backbone(
            weights, random_init=random_init, imagenet=allow_download, allow_download=allow_download
        )
    crop = crop or crop_for(backbone)
    if backend == "torch" or (backend == "auto" and not _onnx_runs_on(torch_device)):
        return TorchEmbedder(backbone, crop, threads=threads, device=torch_device)
    if backend == "onnx":
        return cached_onnx_embedder(backbone, crop, threads, onnx_cache_dir, torch_device)
    try:
        return cached_onnx_embedder(backbone, crop, threads, onnx_cache_dir, torch_device)
    except Exception as exc:  # any exporter/runtime failure: torch gives the same embeddings
        warnings.warn(f"ONNX backend unavailable ({exc}); using torch", stacklevel=2)
        return TorchEmbedder(backbone, crop, threads=threads, device=torch_device)


def _onnx_runs_on(device: torch.device) -> bool:
    """Whether onnxruntime imports and has a provider for ``device``."""
    if not onnxruntime_available():
        return False
    try:
        onnx_providers(device)
    except PolyceptaError:
        return False
    return True
