"""A manifest of inputs for ``polycepta track --manifest FILE``: one video or sequence per line.

Each line is ``SOURCE [DET [NAME]]``, split like a shell command line (quote paths with
spaces); ``#`` starts a comment and blank lines are skipped. SOURCE is a video file or a
MOTChallenge sequence folder (or its seqinfo.ini); DET its detections file (MOTChallenge
det.txt rows), or ``-`` for the sequence's own det/det.txt (a video then runs the detector);
NAME the stem of its results file (default: the folder's name or the video's stem). Relative
paths are relative to the manifest's folder. Every error names the manifest's line.
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass
from pathlib import Path

from polycepta.structures import InputError

NO_DET = "-"
_MAX_FIELDS = 3


@dataclass(frozen=True)
class ManifestEntry:
    """One line: the input, its detections file (None: its own / the detector), the output
    name (None: the default), and the line number (for messages)."""

    source: Path
    det: Path | None
    name: str | None
    line: int


def read_manifest(path: str | Path) -> list[ManifestEntry]:
    """The entries of a manifest file, every path checked to exist.

    Raises:
        InputError: ``FILE:LINE: message`` for a bad line (a missing file, a folder that is
            no sequence, too many fields, a bad or repeated name), or an empty manifest.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot read the manifest ({exc})") from None
    base = path.parent
    entries: list[ManifestEntry] = []
    names: dict[str, int] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        entry = _parse_line(path, base, line, number)
        if entry is None:
            continue
        if entry.name is not None:
            if entry.name in names:
                raise InputError(
                    path, f"name {entry.name!r} is already used on line {names[entry.name]}", number
                )
            names[entry.name] = number
        entries.append(entry)
    if not entries:
        raise InputError(path, "the manifest lists no input (one video or sequence per line)")
    return entries


def _parse_line(path: Path, base: Path, line: str, number: int) -> ManifestEntry | None:
    try:
        fields = shlex.split(line, comments=True)
    except ValueError as exc:  # an unclosed quote
        raise InputError(path, f"cannot split the line: {exc}", number) from None
    if not fields:
        return None
    if len(fields) > _MAX_FIELDS:
        raise InputError(
            path,
            f"{len(fields)} fields; a line is SOURCE [DET [NAME]] (quote paths with spaces)",
            number,
        )
    source = _existing(path, base, fields[0], number, "input")
    if source.is_dir() and not (source / "seqinfo.ini").is_file():
        raise InputError(
            path,
            f"{fields[0]} is not a sequence folder (no seqinfo.ini); one video or sequence "
            "per line",
            number,
        )
    det = None
    if len(fields) > 1 and fields[1] != NO_DET:
        det = _existing(path, base, fields[1], number, "detections file")
        if not det.is_file():
            raise InputError(path, f"detections file {fields[1]} is a folder", number)
    name = fields[2] if len(fields) > 2 else None
    if name is not None and (not name or "/" in name or "\\" in name or name.startswith(".")):
        raise InputError(
            path, f"bad name {name!r}: a file stem, without folders or a leading dot", number
        )
    return ManifestEntry(source, det, name, number)


def _existing(path: Path, base: Path, field: str, number: int, what: str) -> Path:
    found = (base / Path(field).expanduser()).resolve()
    if not found.exists():
        raise InputError(path, f"{what} {field} not found (looked for {found})", number)
    return found
