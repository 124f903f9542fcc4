"""Which backbone weights file to use, found and read once: the first step of the loading
path weights -> backbone (:mod:`~polycepta.embedding.backbone`) -> embedder
(:mod:`~polycepta.embedding.embedder`, runtime and device). :func:`read_weights` is that step.

Resolution order (first hit wins):

1. the explicit ``weights`` argument (a path);
2. ``$POLYCEPTA_BACKBONE_WEIGHTS``;
3. for tracking: the person-ReID backbone shipped in the package (:data:`SHIPPED_BACKBONE`);
   for ImageNet weights (``train-reid``'s start): the user cache dir
   (``$XDG_CACHE_HOME/polycepta`` or ``~/.cache/polycepta``), file :data:`FEATURES_FILE_NAME`
   or torchvision's :data:`TORCHVISION_FILE_NAME`;
4. a download of torchvision's checkpoint into the user cache dir, only when allowed
   (``allow_download=True`` or ``$POLYCEPTA_ALLOW_DOWNLOAD=1``).

An explicit path (1 or 2) that does not exist is an error, not a fall-through: the user asked
for that file. Three layouts are read: a backbone file of ``train-reid`` (format
:data:`BACKBONE_FORMAT`), torchvision's full checkpoint (``features.*`` and ``classifier.*``)
and the features-only file (``0.*`` keys, index 0 of ``nn.Sequential(features, ...)``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from polycepta.io.files import file_sha256
from polycepta.structures import InputError, PolyceptaError

ENV_WEIGHTS = "POLYCEPTA_BACKBONE_WEIGHTS"
ENV_ALLOW_DOWNLOAD = "POLYCEPTA_ALLOW_DOWNLOAD"
FEATURES_FILE_NAME = "mobilenet_v3_small_features_imagenet1k_v1.pt"
TORCHVISION_FILE_NAME = "mobilenet_v3_small-047dcff4.pth"
TORCHVISION_URL = f"https://download.pytorch.org/models/{TORCHVISION_FILE_NAME}"
# torchvision names its checkpoints by the first hex digits of their sha256.
TORCHVISION_HASH_PREFIX = "047dcff4"
BACKBONE_FORMAT = "polycepta-backbone"
# The person-ReID backbone shipped in the package (card: models/REID_BACKBONE.md).
SHIPPED_BACKBONE = Path(__file__).resolve().parent.parent / "models" / "reid_mobilenetv3_small.pt"


class WeightsNotFoundError(PolyceptaError):
    """No backbone weights in any of the places searched (the message lists them)."""


def user_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/polycepta``, else ``~/.cache/polycepta`` (not created here)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "polycepta"


def download_allowed(allow_download: bool = False) -> bool:
    """The argument, or ``$POLYCEPTA_ALLOW_DOWNLOAD`` set to 1/true/yes."""
    env = os.environ.get(ENV_ALLOW_DOWNLOAD, "").strip().lower()
    return allow_download or env in {"1", "true", "yes"}


@dataclass(frozen=True)
class WeightsFile:
    """A weights file as read from disk, once: ``content`` is what ``torch.load`` gave (a
    backbone file's payload, or a state dict in one of torchvision's layouts)."""

    path: Path
    content: Any

    @property
    def is_backbone_file(self) -> bool:
        """Written by ``train-reid`` (``save_backbone_file``), with its shape and metadata."""
        return isinstance(self.content, dict) and self.content.get("format") == BACKBONE_FORMAT


def read_weights(
    weights: str | Path | None = None, *, imagenet: bool = False, allow_download: bool = False
) -> WeightsFile:
    """The weights file the order above picks, read. ``imagenet``: torchvision's ImageNet
    weights are wanted (``train-reid``'s start), so the shipped ReID backbone is no default.

    Raises:
        WeightsNotFoundError: a named file does not exist, or no ImageNet weights anywhere.
        InputError: the file cannot be read as tensors.
    """
    if weights is None and not imagenet and not os.environ.get(ENV_WEIGHTS):
        path = SHIPPED_BACKBONE
    else:
        path = require_weights(weights, allow_download=allow_download)
    return WeightsFile(path, load_state_file(path))


def cache_candidates() -> list[Path]:
    """The files looked for in the user cache dir, in order."""
    folder = user_cache_dir()
    return [folder / FEATURES_FILE_NAME, folder / TORCHVISION_FILE_NAME]


def resolve_weights(
    weights: str | Path | None = None, *, allow_download: bool = False
) -> Path | None:
    """The weights file to use, or ``None`` when there is none (and no download was allowed).

    Raises:
        WeightsNotFoundError: ``weights`` or ``$POLYCEPTA_BACKBONE_WEIGHTS`` names a missing
            file, or a permitted download failed.
    """
    if weights is not None:
        return _existing_file(weights, "the weights argument")
    if os.environ.get(ENV_WEIGHTS):
        return _existing_file(os.environ[ENV_WEIGHTS], f"${ENV_WEIGHTS}")
    for path in cache_candidates():
        if path.is_file():
            return path
    if download_allowed(allow_download):
        return download_weights()
    return None


def require_weights(weights: str | Path | None = None, *, allow_download: bool = False) -> Path:
    """Like :func:`resolve_weights`, but a missing file raises with every place searched."""
    path = resolve_weights(weights, allow_download=allow_download)
    if path is None:
        searched = "\n".join(
            [
                "  - the weights argument (not given)",
                f"  - ${ENV_WEIGHTS} (not set)",
                *(f"  - {p}" for p in cache_candidates()),
            ]
        )
        raise WeightsNotFoundError(
            "MobileNetV3-small ImageNet weights not found. Searched:\n"
            f"{searched}\n"
            f"Put {FEATURES_FILE_NAME} (or torchvision's {TORCHVISION_FILE_NAME}) into "
            f"{user_cache_dir()}, set ${ENV_WEIGHTS} to the file, or allow a download of "
            f"{TORCHVISION_URL} (allow_download=True or {ENV_ALLOW_DOWNLOAD}=1)."
        )
    return path


def download_weights(folder: Path | None = None) -> Path:
    """Download torchvision's checkpoint into ``folder`` (default: user cache dir); sha-checked."""
    folder = folder or user_cache_dir()
    target = folder / TORCHVISION_FILE_NAME
    folder.mkdir(parents=True, exist_ok=True)
    try:
        # Writes to a temporary file and moves it into place, so a failed download leaves nothing.
        torch.hub.download_url_to_file(
            TORCHVISION_URL, str(target), hash_prefix=TORCHVISION_HASH_PREFIX, progress=True
        )
    except (OSError, RuntimeError) as exc:
        raise WeightsNotFoundError(
            f"download of {TORCHVISION_URL} failed ({exc}); put the file into {folder} by hand"
        ) from exc
    return target


def weights_sha256(path: str | Path) -> str:
    """Hex sha256 of a file."""
    return file_sha256(path)


def load_state_file(path: str | Path):
    """``torch.load`` of a weights file (tensors and plain values only, never code).

    Raises:
        InputError: missing, unreadable, corrupt or truncated file.
    """
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise InputError(path, "weights file not found") from None
    except Exception as exc:  # torch.load raises many types for a bad file; all mean the same
        # torch's message advises weights_only=False, which would run code from the file.
        raise InputError(
            path,
            f"cannot be read as a PyTorch state dict of tensors ({type(exc).__name__}): a "
            "corrupt or truncated file, or not a weights file",
        ) from None


def _existing_file(path: str | Path, origin: str) -> Path:
    path = Path(path).expanduser()
    if not path.is_file():
        raise WeightsNotFoundError(f"backbone weights file {path} (from {origin}) not found")
    return path
