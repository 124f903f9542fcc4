"""A person-ReID network from an ONNX file as the tracker's embedder, for comparisons only.

    point = {"cue": "reid-ema", "onnx_reid": "../shared/weights/osnet_x0_25_msmt17.onnx"}
    python bench/tune_tracker.py --grid GRID --split train

``bench/tune_tracker.py`` builds one when a grid point names ``onnx_reid``, so that the peers'
ReID model (OSNet-x0.25, MSMT17) can be run inside polycepta's own tracker on the same
detections: the feature and the association then change one at a time. The file takes
(b, 3, 256, 128) ImageNet-normalised RGB crops and returns one vector per crop, L2-normalised
here; a fixed batch of 1 (the shared OSNet export) is run one crop at a time.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import torch

from polycepta.embedding.crops import CropConfig
from polycepta.embedding.embedder import embed_boxes


class OnnxReidEmbedder:
    """An ONNX person-ReID network as an :class:`~polycepta.embedding.embedder.Embedder`."""

    needs_image = True

    def __init__(self, path: Path, threads: int = 1):
        import onnxruntime as ort

        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        self.input = self.session.get_inputs()[0]
        self.batch = self.input.shape[0] if isinstance(self.input.shape[0], int) else None
        self.dim = int(self.session.get_outputs()[0].shape[-1])
        self.crop = CropConfig(height=int(self.input.shape[2]), width=int(self.input.shape[3]))
        self.fingerprint = "onnx-reid:" + hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]

    def __call__(self, image, boxes):
        return embed_boxes(self, image, boxes)

    def embed_crops(self, batch: torch.Tensor) -> np.ndarray:
        """(n, 3, h, w) normalised crops -> (n, dim) unit vectors."""
        crops = batch.numpy().astype(np.float32)
        step = self.batch or len(crops)
        out = [
            self.session.run(None, {self.input.name: crops[i : i + step]})[0]
            for i in range(0, len(crops), step)
        ]
        vectors = np.concatenate(out).astype(np.float32)
        return vectors / np.maximum(np.linalg.norm(vectors, axis=1, keepdims=True), 1e-12)
