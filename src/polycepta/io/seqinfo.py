"""``seqinfo.ini``: reading and writing a MOTChallenge sequence's metadata file."""

from __future__ import annotations

import math
import re
from pathlib import Path

from polycepta.io.files import write_text_atomic
from polycepta.io.rows import NUMBER, read_text
from polycepta.structures import InputError, SequenceInfo

_INTEGER = re.compile(r"[+-]?[0-9]+")
SEQINFO_KEYS = ("name", "imDir", "frameRate", "seqLength", "imWidth", "imHeight", "imExt")


def read_seqinfo(path: str | Path) -> SequenceInfo:
    """Read a ``seqinfo.ini`` (or the sequence folder holding one).

    All of ``name, imDir, frameRate, seqLength, imWidth, imHeight, imExt`` must be present in the
    ``[Sequence]`` section (keys are matched case-insensitively, as configparser does). The image
    folder is ``<folder>/<imDir>`` whether it exists or not (see
    :func:`polycepta.io.mot.load_sequence`).
    """
    path = Path(path)
    if path.is_dir():
        path = path / "seqinfo.ini"
    values, header_line = _sequence_section(path)
    for key in SEQINFO_KEYS:
        if key.lower() not in values:
            raise InputError(path, f"missing key {key!r} in [Sequence]", header_line)
    frame_rate = _number(path, values, "frameRate", float, 0.0)
    if frame_rate == 0:
        raise InputError(path, "frameRate must be > 0", values["framerate"][1])
    name, image_dir, image_ext = (values[k][0] for k in ("name", "imdir", "imext"))
    for key, text in (("name", name), ("imDir", image_dir), ("imExt", image_ext)):
        if not text:
            raise InputError(path, f"{key} is empty", values[key.lower()][1])
    if not image_ext.startswith("."):
        image_ext = "." + image_ext
    return SequenceInfo(
        name=name,
        frame_rate=frame_rate,
        length=int(_number(path, values, "seqLength", int, 1)),
        width=int(_number(path, values, "imWidth", int, 1)),
        height=int(_number(path, values, "imHeight", int, 1)),
        image_dir=path.parent / image_dir,
        image_ext=image_ext,
    )


def _sequence_section(path: Path) -> tuple[dict[str, tuple[str, int]], int]:
    """The [Sequence] section's values {lower-case key: (text, line)} and its header line."""
    values: dict[str, tuple[str, int]] = {}
    section: str | None = None
    header_line: int | None = None
    for number, raw in enumerate(read_text(path).split("\n"), start=1):
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            section = line[1:-1].strip()
            if section.lower() == "sequence":
                if header_line is not None:
                    raise InputError(path, "second [Sequence] section", number)
                header_line = number
            continue
        if section is None:
            raise InputError(path, f"expected a [Sequence] header, got {line[:40]!r}", number)
        if section.lower() != "sequence":
            continue
        key, sep, value = line.partition("=")
        if not sep:
            raise InputError(path, f"expected key=value, got {line[:40]!r}", number)
        key = key.strip().lower()
        if key in values:
            raise InputError(
                path, f"key {key!r} given twice (first on line {values[key][1]})", number
            )
        values[key] = (value.strip(), number)
    if header_line is None:
        raise InputError(path, "no [Sequence] section")
    return values, header_line


def _number(path: Path, values, key: str, kind: type, minimum: float) -> int | float:
    """The value of ``key`` as ``kind`` (int or float), at least ``minimum``."""
    text, line = values[key.lower()]
    pattern = _INTEGER if kind is int else NUMBER
    if not pattern.fullmatch(text):
        expected = "an integer" if kind is int else "a number"
        raise InputError(path, f"{key} must be {expected}, got {text!r}", line)
    value = kind(text)
    if kind is float and not math.isfinite(value):  # 1e999 matches and overflows
        raise InputError(path, f"{key} must be a finite number, got {text!r}", line)
    if value < minimum:
        raise InputError(path, f"{key} must be >= {minimum}, got {text!r}", line)
    return value


def write_seqinfo(path: str | Path, info: SequenceInfo) -> None:
    """Write ``seqinfo.ini`` for ``info`` (``imDir`` is the image folder's name, default img1)."""
    image_dir = info.image_dir.name if info.image_dir is not None else "img1"
    text = (
        "[Sequence]\n"
        f"name={info.name}\n"
        f"imDir={image_dir}\n"
        f"frameRate={info.frame_rate:g}\n"
        f"seqLength={info.length}\n"
        f"imWidth={info.width}\n"
        f"imHeight={info.height}\n"
        f"imExt={info.image_ext}\n"
    )
    write_text_atomic(path, text)
