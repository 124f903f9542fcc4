"""Temporary files for atomic writes: written beside the target, then ``os.replace``-d over it,
so a reader (or a kill) never sees half a file."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any


def temp_beside(path: str | Path, suffix: str = ".tmp") -> Path:
    """A new empty file in ``path``'s folder (created if missing) with the permissions a plain
    ``open()`` would give (``mkstemp`` alone makes it 0600, and ``os.replace`` keeps that)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(handle)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(name, 0o666 & ~umask)
    return Path(name)


def atomic_torch_save(obj: Any, path: str | Path) -> Path:
    """torch.save to a temporary file in the same folder, then rename: a kill during the write
    leaves the previous file intact."""
    import torch  # only the writers of checkpoints pay for it

    path = Path(path)
    tmp = temp_beside(path)
    try:
        with open(tmp, "wb") as handle:
            torch.save(obj, handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return path
