"""Configuration-only imports stay light: reading or writing a tracker configuration (the CLI's
--help, a tuning grid) must not pay for torch."""

from __future__ import annotations

import subprocess
import sys

import pytest

LIGHT = [
    "polycepta.tracking.config",
    "polycepta.tracking",
    "polycepta.eval",
    "polycepta.eval.results",
    "polycepta.study",
    # Every command's parser: `polycepta --help` builds them all.
    *(
        f"polycepta.commands.{name}"
        for name in (
            "demo",
            "track",
            "track3d",
            "train_reid",
            "eval",
            "eval_reid",
            "study",
            "bench",
            "export",
        )
    ),
]


@pytest.mark.parametrize("module", LIGHT)
def test_import_loads_no_torch(module):
    code = f"import sys, {module}; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", module


def test_the_command_line_builds_without_torch():
    """`polycepta --help` (every subcommand's parser) stays light: under a second, not 3-5 s."""
    code = (
        "import sys; from polycepta.cli import build_parser; build_parser(); "
        "print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_the_check_sees_torch_when_it_is_loaded():
    """The probe itself: a module that does import torch is reported."""
    code = "import sys, polycepta.tracking.cues; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"


def test_the_package_knows_no_data_path():
    """Data roots come from the caller (bench/paths.py, tests/conftest.py, $POLYCEPTA_DATA):
    no module builds a path to the shared folder."""
    from pathlib import Path

    import polycepta

    package = Path(polycepta.__file__).parent
    for module in package.rglob("*.py"):
        text = module.read_text()
        for needle in ('"shared"', "'shared'", "../shared", "parents[3]"):
            assert needle not in text, f"{module.relative_to(package)} names {needle}"


def test_bench_without_a_sequence_asks_for_one(monkeypatch, tmp_path, capsys):
    from polycepta.cli import main

    monkeypatch.setenv("POLYCEPTA_DATA", str(tmp_path))
    assert main(["bench", "--random-backbone"]) == 2
    err = capsys.readouterr().err
    assert "POLYCEPTA_DATA" in err and str(tmp_path) in err
