"""The embedding stage: box crops -> MobileNetV3-small -> (n, 576) appearance embeddings.

Modules, each importing only those above it:
    weights   finding, downloading and reading the ImageNet weights
    crops     boxes of a frame -> one normalised (n, 3, h, w) batch
    backbone  the network and ``load_backbone``
    embedder  torch / onnxruntime embedders and ``make_embedder``
    cache     embeddings of every box of a sequence, computed once
"""

from polycepta.embedding.backbone import FEATURE_DIM, Backbone, backbone_fingerprint, load_backbone
from polycepta.embedding.cache import (
    CachedEmbeddings,
    CacheError,
    CorruptCacheError,
    EmbeddingTable,
    StaleCacheError,
    build_cache,
    load_cache,
)
from polycepta.embedding.crops import IMAGENET_MEAN, IMAGENET_STD, CropConfig, crop_batch
from polycepta.embedding.embedder import (
    Embedder,
    OnnxEmbedder,
    TorchEmbedder,
    export_backbone_onnx,
    make_embedder,
)
from polycepta.embedding.weights import (
    WeightsNotFoundError,
    resolve_weights,
    user_cache_dir,
    weights_sha256,
)

__all__ = [
    "FEATURE_DIM",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "Backbone",
    "CacheError",
    "CachedEmbeddings",
    "CorruptCacheError",
    "CropConfig",
    "Embedder",
    "EmbeddingTable",
    "OnnxEmbedder",
    "StaleCacheError",
    "TorchEmbedder",
    "WeightsNotFoundError",
    "backbone_fingerprint",
    "build_cache",
    "crop_batch",
    "export_backbone_onnx",
    "load_backbone",
    "load_cache",
    "make_embedder",
    "resolve_weights",
    "user_cache_dir",
    "weights_sha256",
]
