"""Any ONNX person-ReID network as an embedder (``track --cue reid --reid-onnx FILE``).

The file's first input is read as (n, 3, H, W) ImageNet-normalised RGB (torchreid's and
BoxMOT's convention), its first output as the (n, d) embedding. H and W come from the model;
an export whose batch dimension is fixed at 1 is run one crop per call.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from polycepta.devices import (
    DEFAULT_DEVICE,
    onnx_cuda_available,
    onnx_providers,
    resolve_device,
)
from polycepta.embedding.crops import CropConfig
from polycepta.embedding.embedder import embed_boxes, onnx_session
from polycepta.embedding.weights import weights_sha256
from polycepta.structures import InputError


class OnnxReidEmbedder:
    """An external ONNX ReID model. Attributes as :class:`~polycepta.embedding.embedder.Embedder`:
    ``dim`` is the model's output width, ``crop`` its input size, ``fingerprint`` the file's
    sha256. ``device``: ``cpu``, ``cuda`` or ``auto`` (a GPU through onnxruntime's CUDA
    provider)."""

    def __init__(
        self,
        onnx_path: str | Path,
        threads: int | None = None,
        crop: CropConfig | None = None,
        device: str = DEFAULT_DEVICE,
    ):
        # auto: the GPU only where onnxruntime can use one (no torch fallback for this file).
        if device == "auto" and not onnx_cuda_available():
            device = "cpu"
        providers = onnx_providers(resolve_device(device))  # refused before the file is read
        try:
            self.session = onnx_session(onnx_path, threads, providers)
        except Exception as exc:  # onnxruntime raises its own, unexported exception types
            raise InputError(onnx_path, f"cannot be loaded as an ONNX model: {exc}") from None
        model_input = self.session.get_inputs()[0]
        shape = model_input.shape
        if len(shape) != 4 or shape[1] != 3 or not all(isinstance(s, int) for s in shape[2:]):
            raise InputError(onnx_path, f"input {model_input.name} is {shape}, not (n, 3, H, W)")
        out_shape = self.session.get_outputs()[0].shape
        if len(out_shape) != 2 or not isinstance(out_shape[1], int):
            raise InputError(onnx_path, f"output is {out_shape}, not (n, d)")
        self.input_name = model_input.name
        self.batch_one = shape[0] == 1
        self.dim = int(out_shape[1])
        base = crop or CropConfig()
        self.crop = CropConfig(shape[2], shape[3], base.min_side, base.min_visible_fraction)
        self.fingerprint = weights_sha256(onnx_path)

    def __call__(self, image: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """image: (H, W, 3) uint8 RGB, boxes: (n, 4) -> ((n, d) float32, (n,) bool valid)."""
        return embed_boxes(self, image, boxes)

    def embed_crops(self, batch: torch.Tensor) -> np.ndarray:
        """batch: (n, 3, H, W) float32 normalised -> (n, d) float32."""
        crops = np.ascontiguousarray(batch.numpy(), dtype=np.float32)
        if len(crops) == 0:
            return np.zeros((0, self.dim), dtype=np.float32)
        if self.batch_one:
            rows = [self.session.run(None, {self.input_name: c[None]})[0] for c in crops]
            return np.concatenate(rows).astype(np.float32)
        return self.session.run(None, {self.input_name: crops})[0].astype(np.float32)

    @property
    def input_size(self) -> tuple[int, int]:
        return self.crop.size
