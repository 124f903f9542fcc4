"""Atomic writes: a file is written beside its target under a temporary name, then
``os.replace``-d over it, so a reader (or a kill) never sees half a file. Every writer of the
package goes through :func:`atomic_write`."""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from collections.abc import Iterator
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


@contextlib.contextmanager
def atomic_write(path: str | Path, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside ``path`` to write; when the block ends normally it
    replaces ``path``, otherwise it is removed and ``path`` is left as it was. ``suffix`` is
    the temporary name's ending (writers that pick a format by suffix need the real one)."""
    path = Path(path)
    tmp = temp_beside(path, suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(OSError):  # already moved into place, or never written
            tmp.unlink(missing_ok=True)


def file_sha256(path: str | Path, chunk_bytes: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes, read in chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(chunk_bytes):
            digest.update(chunk)
    return digest.hexdigest()


def write_text_atomic(path: str | Path, text: str, encoding: str = "ascii") -> None:
    """``text`` to ``path`` atomically, ``\\n`` line ends; creates missing parent folders.
    Tracking files are ASCII; reports pass ``encoding="utf-8"`` (names come from folders)."""
    with atomic_write(path) as tmp, open(tmp, "w", encoding=encoding, newline="\n") as out:
        out.write(text)


def atomic_torch_save(obj: Any, path: str | Path) -> Path:
    """torch.save through :func:`atomic_write` (flushed to disk before the rename): a kill
    during the write leaves the previous file intact."""
    import torch  # only the writers of checkpoints pay for it

    with atomic_write(path) as tmp, open(tmp, "wb") as handle:
        torch.save(obj, handle)
        handle.flush()
        os.fsync(handle.fileno())
    return Path(path)
