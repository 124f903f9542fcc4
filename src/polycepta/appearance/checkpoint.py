"""Polycepta checkpoints: config + parameters + training metadata in one file, written
atomically, loaded with clear errors. The package ships a default model in ``polycepta/models``.
"""

from __future__ import annotations

import io
import json
from dataclasses import fields
from pathlib import Path
from typing import Any

import torch

from polycepta.appearance.model import Polycepta, PolyceptaConfig
from polycepta.io.files import atomic_torch_save
from polycepta.structures import PolyceptaError

FORMAT = "polycepta-checkpoint"
FORMAT_VERSION = 1
DEFAULT_MODEL = Path(__file__).resolve().parent.parent / "models" / "polycepta_mot_halfval.pt"


class CheckpointError(PolyceptaError):
    """A checkpoint that is missing, truncated, corrupt or of another kind."""


def _plain(value: Any) -> Any:
    if hasattr(value, "item"):  # NumPy / torch scalars
        return value.item()
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"checkpoint metadata cannot hold {type(value).__name__}")


def save_checkpoint(
    path: str | Path,
    model: torch.nn.Module,
    kind: str = "polycepta",
    backbone_state: dict[str, torch.Tensor] | None = None,
    **metadata: Any,
) -> Path:
    """Write a model checkpoint; ``kind`` is "polycepta" or "reid"; metadata must be plain data.

    ``backbone_state``: the backbone tensors trained with the model (``train
    --finetune-backbone``), to load over the base weights named by the metadata's
    ``backbone_fingerprint``; None when the backbone stayed frozen.
    """
    config = getattr(model, "config", None)
    # Plain JSON-like data only, so that loading never needs to unpickle arbitrary objects.
    metadata = json.loads(json.dumps(metadata, default=_plain))
    payload = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "kind": kind,
        "config": config.to_dict() if hasattr(config, "to_dict") else None,
        "state_dict": model.state_dict(),
        "metadata": metadata,
    }
    if backbone_state is not None:
        payload["backbone_state"] = {k: v.detach().cpu() for k, v in backbone_state.items()}
    return atomic_torch_save(payload, path)


def read_checkpoint(path: str | Path, kind: str | None = None) -> dict:
    """The raw payload of a checkpoint, checked; ``kind`` asserts which model it holds."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    data = path.read_bytes()
    try:
        payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for damaged zip archives
        raise CheckpointError(
            f"{path}: checkpoint is truncated or corrupt ({len(data)} bytes; {type(exc).__name__})"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a polycepta checkpoint")
    if payload.get("version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint format version {payload.get('version')}, "
            f"this polycepta reads version {FORMAT_VERSION}"
        )
    if kind is not None and payload.get("kind") != kind:
        raise CheckpointError(f"{path}: holds a {payload.get('kind')!r} model, expected {kind!r}")
    return payload


def config_from_dict(values: dict, path: str | Path = "<checkpoint>") -> PolyceptaConfig:
    known = {f.name for f in fields(PolyceptaConfig)}
    unknown = set(values) - known
    if unknown:
        raise CheckpointError(f"{path}: unknown config fields {sorted(unknown)}")
    if values.get("memory") == "gated" and "memory_gate_inputs" not in values:
        # Memory cells saved before the gate's inputs were a field read H_t too.
        values = {**values, "memory_gate_inputs": "state+agreement"}
    return PolyceptaConfig(**values)


def load_polycepta(path: str | Path | None = None) -> tuple[Polycepta, dict]:
    """A Polycepta cell in eval mode and the checkpoint's metadata; ``None`` = the shipped model."""
    model, meta, _ = load_polycepta_with_backbone(path)
    return model, meta


def load_polycepta_with_backbone(
    path: str | Path | None = None,
) -> tuple[Polycepta, dict, dict[str, torch.Tensor] | None]:
    """As :func:`load_polycepta`, plus the backbone tensors trained with the cell (None when
    the backbone stayed frozen)."""
    path = Path(path) if path is not None else DEFAULT_MODEL
    if not path.is_file() and path == DEFAULT_MODEL:
        raise CheckpointError(
            f"{path}: the default model is not in this installation; train one with "
            "`polycepta train` and pass it with --model"
        )
    payload = read_checkpoint(path, kind="polycepta")
    model = Polycepta(config_from_dict(payload["config"], path))
    backbone_state = payload.get("backbone_state")
    if backbone_state is not None and not (
        isinstance(backbone_state, dict)
        and all(isinstance(v, torch.Tensor) for v in backbone_state.values())
    ):
        raise CheckpointError(f"{path}: backbone_state is not a dict of tensors")
    return _with_parameters(model, payload, path), payload.get("metadata", {}), backbone_state


def _with_parameters(model: torch.nn.Module, payload: dict, path: Path) -> torch.nn.Module:
    """The model in eval mode with the checkpoint's parameters, or a clear CheckpointError."""
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        raise CheckpointError(f"{path}: parameters do not match its config ({first})") from None
    return model.eval()


def load_reid(path: str | Path):
    """A trained ReID head (see :mod:`polycepta.appearance.reid`) and its metadata."""
    from polycepta.appearance.reid import ReidHead, ReidHeadConfig

    path = Path(path)
    payload = read_checkpoint(path, kind="reid")
    model = ReidHead(ReidHeadConfig(**payload["config"]))
    return _with_parameters(model, payload, path), payload.get("metadata", {})


def check_model_backbone(
    meta: dict, fingerprint: str, random_backbone: bool = False, what: str = "the Polycepta model"
) -> None:
    """A model must run on the embeddings it was trained on: its metadata's backbone
    (fine-tuned, else base) fingerprint against the embedder's (a checkpoint without one, as
    from before fingerprints were recorded, passes)."""
    expected = meta.get("finetuned_fingerprint") or meta.get("backbone_fingerprint")
    if expected and expected != fingerprint and not random_backbone:
        raise PolyceptaError(
            f"{what} was trained on backbone weights {expected[:12]}, but the "
            f"embedder uses {fingerprint[:12]}: pass the matching --weights"
        )
