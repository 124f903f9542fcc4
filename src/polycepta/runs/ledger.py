"""What a run finished, with which settings: the small manifest behind ``--skip-existing``.

One JSON object per line in ``<out>/polycepta-finished.jsonl``, appended by the driver (one
writer, flushed to disk) after each input's files are in place:
``{"name", "settings", "input", "output", "sha256"}`` and what the run measured (frames,
seconds; for information only). An input is skipped when its latest
line has the same settings digest (everything that changes the result: tracker config,
appearance options, model files, score rule, ...), the same input digest (its detections and
frames' description) and its output file still has that sha256. Anything else re-tracks it:
a changed setting, edited detections, a result file deleted or edited by hand. A line cut
short by a kill during the append is ignored (that input is tracked again).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

from polycepta.io.files import file_sha256

LEDGER_NAME = "polycepta-finished.jsonl"


def digest(value) -> str:
    """sha256 of a JSON-able value (paths and other objects by ``str``), key order ignored."""
    text = json.dumps(value, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def file_digest(path: str | Path | None) -> str | None:
    """sha256 of a file's bytes, None for no file (a setting's model or weights file)."""
    return None if path is None else file_sha256(path)


@dataclass(frozen=True)
class Finished:
    """One finished input: its output name, the digests it was made with, its output file."""

    name: str
    settings: str
    input: str
    output: str
    sha256: str

    def still_valid(self, settings: str, input_digest: str, folder: Path) -> bool:
        """Same settings and input, and the output file (``output`` is relative to the
        ledger's ``folder``) is still the one written."""
        if (self.settings, self.input) != (settings, input_digest):
            return False
        path = folder / self.output
        return path.is_file() and file_sha256(path) == self.sha256


class Ledger:
    """The finished inputs of an output folder (see the module docstring)."""

    def __init__(self, folder: str | Path):
        self.path = Path(folder) / LEDGER_NAME
        self.entries: dict[str, Finished] = {}
        if self.path.is_file():
            for line in self.path.read_text(encoding="utf-8", errors="replace").splitlines():
                entry = _parse(line)
                if entry is not None:
                    self.entries[entry.name] = entry

    def is_done(self, name: str, settings: str, input_digest: str) -> bool:
        entry = self.entries.get(name)
        return entry is not None and entry.still_valid(settings, input_digest, self.path.parent)

    def record(self, name: str, settings: str, input_digest: str, output: Path, **measured) -> None:
        """Append that ``name`` finished (its output written), durably; ``measured``: JSON
        values written beside it (frames, seconds)."""
        # Relative to the ledger: the folder may be named another way (or moved) next time.
        relative = os.path.relpath(Path(output).resolve(), self.path.parent.resolve())
        entry = Finished(name, settings, input_digest, relative, file_sha256(output))
        self.entries[name] = entry
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a+b") as handle:
            # After a line cut short by a kill, start a new one (else both lines are lost).
            handle.seek(0, os.SEEK_END)
            torn = handle.tell() > 0 and _last_byte(handle) != b"\n"
            line = json.dumps({**measured, **entry.__dict__}, sort_keys=True) + "\n"
            handle.write((("\n" if torn else "") + line).encode())
            handle.flush()
            os.fsync(handle.fileno())


def _last_byte(handle) -> bytes:
    handle.seek(-1, os.SEEK_END)
    return handle.read(1)


def _parse(line: str) -> Finished | None:
    try:
        values = json.loads(line)
        return Finished(**{k: str(values[k]) for k in Finished.__dataclass_fields__})
    except (json.JSONDecodeError, KeyError, TypeError):
        return None  # a line cut short by a kill: its input is simply tracked again
