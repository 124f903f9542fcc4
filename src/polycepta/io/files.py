"""Temporary files for atomic writes: written beside the target, then ``os.replace``-d over it,
so a reader (or a kill) never sees half a file."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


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
