"""The README's Python snippets run, and the library loop writes the CLI's result file."""

from __future__ import annotations

import re

from conftest import REPO
from polycepta.cli import main


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", (REPO / "README.md").read_text(), flags=re.S)


def test_readme_library_snippet_reproduces_the_cli(tmp_path, shared_data, monkeypatch):
    [snippet] = [b for b in python_blocks() if "tracker.update" in b]
    sequence = shared_data / "MOT15" / "train" / "TUD-Campus"
    code = snippet.replace('"../shared/data/MOT15/train/TUD-Campus"', repr(str(sequence)))
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {})
    assert main(["track", str(sequence), "--out", str(tmp_path / "cli"), "--quiet"]) == 0
    ours = (tmp_path / "TUD-Campus.txt").read_bytes()
    assert len(ours) > 1000 and ours == (tmp_path / "cli" / "TUD-Campus.txt").read_bytes()


def test_every_readme_snippet_is_tested():
    assert len(python_blocks()) == 1


def test_readme_loop_with_half_size_frames_reproduces_the_cli_on_1080p(
    tmp_path, shared_data, monkeypatch
):
    """The snippet's note: frames >= 1000 px tall are decoded at half size by the CLI."""
    [snippet] = [b for b in python_blocks() if "tracker.update" in b]
    sequence = shared_data / "MOT16" / "train-first30" / "MOT16-02"
    code = (
        snippet.replace('"../shared/data/MOT15/train/TUD-Campus"', repr(str(sequence)))
        .replace(
            "read_image(seq.info.image_path(frame))",
            "read_image(seq.info.image_path(frame), reduce=2)",
        )
        .replace(
            "seq.det.detections(frame), image)",
            "seq.det.detections(frame), image, frame_scale=0.5)",
        )
    )
    assert "reduce=2" in code and "frame_scale=0.5" in code
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {})
    assert main(["track", str(sequence), "--out", str(tmp_path / "cli"), "--quiet"]) == 0
    ours = (tmp_path / "TUD-Campus.txt").read_bytes()
    assert len(ours) > 1000 and ours == (tmp_path / "cli" / "MOT16-02.txt").read_bytes()
