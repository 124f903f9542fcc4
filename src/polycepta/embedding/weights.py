"""Finding, downloading and reading the backbone's ImageNet weights.

Resolution order (first hit wins):

1. the explicit ``weights`` argument (a path);
2. ``$POLYCEPTA_BACKBONE_WEIGHTS``;
3. the user cache dir (``$XDG_CACHE_HOME/polycepta`` or ``~/.cache/polycepta``), file
   :data:`FEATURES_FILE_NAME` or torchvision's :data:`TORCHVISION_FILE_NAME`;
4. a download of torchvision's checkpoint into the user cache dir, only when allowed
   (``allow_download=True`` or ``$POLYCEPTA_ALLOW_DOWNLOAD=1``).

An explicit path (1 or 2) that does not exist is an error, not a fall-through: the user asked
for that file. Two layouts are read: torchvision's full checkpoint (``features.*`` and
``classifier.*``; the classifier is ignored) and the features-only file (``0.*`` keys, index 0 of
``nn.Sequential(features, ...)``).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping
from pathlib import Path

import torch

from polycepta.structures import InputError, PolyceptaError

ENV_WEIGHTS = "POLYCEPTA_BACKBONE_WEIGHTS"
ENV_ALLOW_DOWNLOAD = "POLYCEPTA_ALLOW_DOWNLOAD"
FEATURES_FILE_NAME = "mobilenet_v3_small_features_imagenet1k_v1.pt"
TORCHVISION_FILE_NAME = "mobilenet_v3_small-047dcff4.pth"
TORCHVISION_URL = f"https://download.pytorch.org/models/{TORCHVISION_FILE_NAME}"
# torchvision names its checkpoints by the first hex digits of their sha256.
TORCHVISION_HASH_PREFIX = "047dcff4"
_HASH_CHUNK_BYTES = 1 << 20
_FEATURES_PREFIX = "features."
_SEQUENTIAL_PREFIX = "0."
_CLASSIFIER_PREFIX = "classifier."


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
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_HASH_CHUNK_BYTES):
            digest.update(chunk)
    return digest.hexdigest()


def read_features_state(path: str | Path, expected: Mapping[str, torch.Tensor]) -> dict:
    """Read a checkpoint in either layout as a ``features.*`` state dict, checked key by key.

    Args:
        path: torchvision full checkpoint or features-only file.
        expected: the target module's state dict (names and shapes to match), ``features.*``.
    Returns:
        state dict with exactly the keys of ``expected``.
    Raises:
        InputError: unreadable/corrupt file, missing or unexpected keys, or shape mismatches.
    """
    return features_state(load_state_file(path), expected, path)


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


def features_state(raw, expected: Mapping[str, torch.Tensor], path: str | Path) -> dict:
    """A loaded checkpoint (either layout) as a ``features.*`` state dict with exactly the keys
    of ``expected``; ``path`` names the file in errors (see :func:`read_features_state`)."""
    if not isinstance(raw, Mapping) or not all(isinstance(v, torch.Tensor) for v in raw.values()):
        raise InputError(path, "is not a state dict of tensors")

    state = {}
    unexpected = []
    for key, value in raw.items():
        if key.startswith(_CLASSIFIER_PREFIX):
            continue  # torchvision's ImageNet head; the embedding stops before it
        if key.startswith(_SEQUENTIAL_PREFIX):
            key = _FEATURES_PREFIX + key[len(_SEQUENTIAL_PREFIX) :]
        if key in expected:
            state[key] = value
        else:
            unexpected.append(key)
    missing = [k for k in expected if k not in state]
    if missing or unexpected:
        raise InputError(
            path,
            "is not a MobileNetV3-small checkpoint: "
            f"{len(missing)} missing keys {_first(missing)}, "
            f"{len(unexpected)} unexpected keys {_first(unexpected)}",
        )
    wrong = [k for k, v in state.items() if v.shape != expected[k].shape]
    if wrong:
        k = wrong[0]
        raise InputError(
            path,
            f"{len(wrong)} tensors have the wrong shape, e.g. {k}: "
            f"{tuple(state[k].shape)} instead of {tuple(expected[k].shape)}",
        )
    return state


def _existing_file(path: str | Path, origin: str) -> Path:
    path = Path(path).expanduser()
    if not path.is_file():
        raise WeightsNotFoundError(f"backbone weights file {path} (from {origin}) not found")
    return path


_KEYS_SHOWN = 3  # enough to recognise the layout in an error message


def _first(keys: list[str]) -> str:
    shown = ", ".join(keys[:_KEYS_SHOWN])
    return f"[{shown}{', ...' if len(keys) > _KEYS_SHOWN else ''}]"
