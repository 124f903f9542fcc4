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
