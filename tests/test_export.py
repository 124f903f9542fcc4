"""TorchScript and ONNX exports of the step give the eager outputs."""

from __future__ import annotations

import pytest
import torch

from polycepta.appearance.export import check_onnx, export_onnx, export_torchscript, script_step
from polycepta.appearance.model import Polycepta, PolyceptaConfig


def _trained_like(config=None) -> Polycepta:
    torch.manual_seed(0)
    model = Polycepta(config or PolyceptaConfig())
    with torch.no_grad():
        model.proj_x.weight.normal_(std=0.1)  # leave the identity start: test every path
        model.d_skip.uniform_(0.5, 1.5)
    return model.eval()


@pytest.mark.parametrize("switches", [{}, {"use_vrr": False}, {"use_update_gate": False}])
def test_scripted_step_equals_eager(switches):
    model = _trained_like(PolyceptaConfig(**switches))
    scripted = script_step(model)
    x, h = torch.randn(9, 576), torch.randn(9, 24)
    with torch.no_grad():
        want = model.step(x, h)
        got = scripted(x, h)
    torch.testing.assert_close(got[0], want[0], atol=1e-6, rtol=0)
    torch.testing.assert_close(got[1], want[1], atol=1e-6, rtol=0)


def test_torchscript_file_round_trip(tmp_path):
    model = _trained_like()
    loaded = torch.jit.load(str(export_torchscript(model, tmp_path / "step.pt")))
    x, h = torch.randn(3, 576), torch.randn(3, 24)
    with torch.no_grad():
        torch.testing.assert_close(loaded(x, h)[1], model.step(x, h)[1], atol=1e-6, rtol=0)


def test_onnx_matches_torch(tmp_path):
    pytest.importorskip("onnxruntime")
    model = _trained_like()
    path = export_onnx(model, tmp_path / "step.onnx")
    assert check_onnx(model, path, n=1) < 1e-4
    assert check_onnx(model, path, n=33) < 1e-4


@pytest.mark.parametrize("fmt", ["torchscript", "onnx"])
def test_export_command_on_the_shipped_model(tmp_path, capsys, fmt):
    if fmt == "onnx":
        pytest.importorskip("onnxruntime")
    from polycepta.cli import main

    out = tmp_path / ("step.onnx" if fmt == "onnx" else "step.pt")
    assert main(["export", "--format", fmt, "--out", str(out)]) == 0
    assert out.is_file()
    diff = float(capsys.readouterr().out.split("max abs difference ")[1].split()[0])
    assert diff < 1e-4


def test_export_command_reports_a_missing_model(tmp_path, capsys):
    from polycepta.cli import main

    assert main(["export", "--model", str(tmp_path / "none.pt")]) == 2
    assert "checkpoint not found" in capsys.readouterr().err


def test_the_exported_step_is_cached_and_a_stale_cache_is_exported_again(tmp_path, monkeypatch):
    pytest.importorskip("onnxruntime")
    import io

    import polycepta.appearance.export as export

    original = export._write_onnx_step
    exports = []

    def counting(*args, **kwargs):
        exports.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(export, "_write_onnx_step", counting)
    torch.manual_seed(0)
    model = Polycepta(PolyceptaConfig(memory="gated")).eval()
    export.onnx_step_session(model, cache_dir=tmp_path)
    (cached,) = tmp_path.glob("polycepta_step_*.onnx")
    again = export.onnx_step_session(model, cache_dir=tmp_path)
    assert exports == [1]  # the second session came from the cache
    assert export._step_parity(again, model) < 1e-5
    # A graph that no longer gives this model's numbers (other weights under its name).
    buffer = io.BytesIO()
    original(Polycepta(PolyceptaConfig(memory="gated", identity_init=False)).eval(), buffer, True)
    cached.write_bytes(buffer.getvalue())
    fresh = export.onnx_step_session(model, cache_dir=tmp_path)
    assert exports == [1, 1] and export._step_parity(fresh, model) < 1e-5
    cached.write_bytes(b"not onnx")  # damaged: exported again too
    export.onnx_step_session(model, cache_dir=tmp_path)
    assert exports == [1, 1, 1]
