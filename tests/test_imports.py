"""Configuration-only imports stay light: reading or writing a tracker configuration (the CLI's
--help, a tuning grid) must not pay for torch."""

from __future__ import annotations

import subprocess
import sys

import pytest

LIGHT = ["polycepta.tracking.config", "polycepta.tracking", "polycepta.eval", "polycepta.study"]


@pytest.mark.parametrize("module", LIGHT)
def test_import_loads_no_torch(module):
    code = f"import sys, {module}; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", module


def test_the_check_sees_torch_when_it_is_loaded():
    """The probe itself: a module that does import torch is reported."""
    code = "import sys, polycepta.tracking.cues; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"
