"""Frame windows of sequences as sequences of their own (the half-val protocol on disk).

A window is written as a real MOTChallenge folder: ``seqinfo.ini`` with the window's length,
``gt/gt.txt`` and ``det/det.txt`` holding the window's rows renumbered from frame 1 (the
original lines otherwise unchanged, so MOT15 and MOT16 layouts keep their protocol), and
``img1/`` of symbolic links to the original images. Every tool then runs on it unchanged.
"""

from __future__ import annotations

import configparser
import os
from pathlib import Path

from polycepta.io.files import write_text_atomic
from polycepta.io.mot import read_seqinfo
from polycepta.structures import InputError


def _window_lines(path: Path, first: int, last: int) -> str:
    out = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        head, sep, rest = line.partition(",")
        try:
            frame = int(float(head))
        except ValueError:
            raise InputError(path, f"frame {head!r} is not a number", number) from None
        if first <= frame <= last:
            out.append(f"{frame - first + 1}{sep}{rest}")
    return "".join(f"{line}\n" for line in out)


def write_frame_window(folder: str | Path, first: int, last: int, out_root: str | Path) -> Path:
    """Frames ``first..last`` (inclusive) of a MOTChallenge sequence as ``out_root/<name>``."""
    folder = Path(folder)
    info = read_seqinfo(folder / "seqinfo.ini")
    if not 1 <= first <= last <= info.length:
        raise InputError(folder, f"frame window {first}..{last} outside 1..{info.length}")
    out = Path(out_root) / info.name
    parser = configparser.ConfigParser()
    parser.optionxform = str
    parser.read(folder / "seqinfo.ini")
    parser["Sequence"]["seqLength"] = str(last - first + 1)
    (out / "gt").mkdir(parents=True, exist_ok=True)
    with (out / "seqinfo.ini").open("w") as handle:
        parser.write(handle, space_around_delimiters=False)
    for sub in ("gt/gt.txt", "det/det.txt"):
        if (folder / sub).is_file():
            (out / sub).parent.mkdir(parents=True, exist_ok=True)
            write_text_atomic(out / sub, _window_lines(folder / sub, first, last))
    if info.image_dir is not None and info.image_dir.is_dir():
        images = out / info.image_dir.name
        images.mkdir(exist_ok=True)
        for frame in range(first, last + 1):
            link = images / info.image_path(frame - first + 1).name
            if link.is_symlink() or link.exists():
                link.unlink()
            os.symlink(info.image_path(frame).resolve(), link)
    return out
