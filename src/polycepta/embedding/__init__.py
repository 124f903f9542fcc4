"""The embedding stage: box crops -> MobileNetV3-small -> (n, 576) appearance embeddings.

Modules, each importing only those above it:
    weights   finding, downloading and reading the ImageNet weights
    crops     boxes of a frame -> one normalised (n, 3, h, w) batch
    backbone  the network and ``load_backbone``
    embedder  torch / onnxruntime embedders and ``make_embedder``
    tables    embeddings of a box table's rows, looked up by (frame, track_id)
    cache     embeddings of every box of a sequence, computed once

Names are imported lazily, on first use."""

from __future__ import annotations

from polycepta.lazy import lazy_getattr

_PUBLIC = {
    "FEATURE_DIM": "polycepta.embedding.backbone",
    "Backbone": "polycepta.embedding.backbone",
    "backbone_fingerprint": "polycepta.embedding.backbone",
    "load_backbone": "polycepta.embedding.backbone",
    "CachedEmbeddings": "polycepta.embedding.tables",
    "CacheError": "polycepta.embedding.cache",
    "CorruptCacheError": "polycepta.embedding.cache",
    "EmbeddingTable": "polycepta.embedding.tables",
    "StaleCacheError": "polycepta.embedding.cache",
    "build_cache": "polycepta.embedding.cache",
    "load_cache": "polycepta.embedding.cache",
    "IMAGENET_MEAN": "polycepta.embedding.crops",
    "IMAGENET_STD": "polycepta.embedding.crops",
    "CropConfig": "polycepta.embedding.crops",
    "crop_batch": "polycepta.embedding.crops",
    "Embedder": "polycepta.embedding.embedder",
    "OnnxEmbedder": "polycepta.embedding.embedder",
    "TorchEmbedder": "polycepta.embedding.embedder",
    "export_backbone_onnx": "polycepta.embedding.embedder",
    "make_embedder": "polycepta.embedding.embedder",
    "WeightsNotFoundError": "polycepta.embedding.weights",
    "resolve_weights": "polycepta.embedding.weights",
    "user_cache_dir": "polycepta.embedding.weights",
    "weights_sha256": "polycepta.embedding.weights",
}

__all__ = sorted(_PUBLIC)

__getattr__ = lazy_getattr(__name__, _PUBLIC)
