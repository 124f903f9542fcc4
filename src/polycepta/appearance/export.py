"""Export of the Polycepta step for deployment (paper: Experimental Setup, a TorchScript model
in a C++ tracker), and to ONNX with the appearance state as an explicit input and output.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np
import torch
from torch import nn

from polycepta.appearance.fused import FusedStep
from polycepta.appearance.model import Polycepta
from polycepta.embedding.embedder import ONNX_OPSET, onnx_session
from polycepta.io.files import atomic_write
from polycepta.structures import PolyceptaError


class _Step(nn.Module):
    """forward(x (n, d_f), h (n, w)) -> (x_hat (n, d_f), h (n, w)): the step as a graph."""

    def __init__(self, cell: Polycepta):
        super().__init__()
        self.cell = cell

    def forward(self, x: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.cell.step(x, h)


class _FusedStep(nn.Module):
    """forward(x (n, d_f), h (n, w)) -> (x_hat, h[, gate]): the fused form, for ONNX."""

    def __init__(self, cell: Polycepta, with_gate: bool):
        super().__init__()
        self.fused = FusedStep(cell)
        self.with_gate = with_gate

    def forward(self, x: torch.Tensor, h: torch.Tensor):
        x_hat, h_new, gate = self.fused(x, h)
        return (x_hat, h_new, gate) if self.with_gate else (x_hat, h_new)


_STEP_OUTPUTS = ("x_hat", "h_new")
_GATE_OUTPUT = "gate"


def _write_onnx_step(model: Polycepta, target, with_gate: bool) -> None:
    """The step in its fused form (:mod:`polycepta.appearance.fused`: the same numbers in
    fewer operators, no complex tensors) as an ONNX graph with inputs x (n, d_f), h (n, w) and
    outputs x_hat, h_new[, gate], the batch axis dynamic; ``target`` a path or a buffer."""
    cfg = model.config
    module = _FusedStep(model.eval(), with_gate)
    outputs = [*_STEP_OUTPUTS, _GATE_OUTPUT] if with_gate else list(_STEP_OUTPUTS)
    torch.onnx.export(
        module,
        (torch.randn(4, cfg.d_feature), torch.zeros(4, cfg.state_width)),
        target,
        input_names=["x", "h"],
        output_names=outputs,
        dynamic_axes={name: {0: "n"} for name in ("x", "h", *outputs)},
        opset_version=ONNX_OPSET,
        dynamo=False,
    )


def onnx_step_session(model: Polycepta, threads: int = 1, cache_dir: Path | None = None):
    """An onnxruntime session of ``step_with_gate`` (inputs x, h; outputs x_hat, h_new, gate).

    The step is a few dozen small operators: onnxruntime dispatches them with less overhead
    than TorchScript at tracking batch sizes (bench/bench_states.py). The export (about 1-2 s)
    is kept in the cache (``cache_dir``, default the user cache's ``onnx/``) under the model's
    weights and settings; a cached graph is used only if it still gives the fused step's
    numbers (a changed exporter or step code re-exports).
    """
    import io

    path = _step_cache_path(model, cache_dir)
    if path.is_file():
        try:
            session = onnx_session(path.read_bytes(), threads)
            if _step_parity(session, model) <= _CACHE_TOLERANCE:
                return session
        except Exception:  # a damaged or foreign file: export again over it
            pass
    buffer = io.BytesIO()
    _write_onnx_step(model, buffer, with_gate=True)
    with contextlib.suppress(OSError):  # a read-only cache only costs the next run's export
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path) as tmp:
            Path(tmp).write_bytes(buffer.getvalue())
    return onnx_session(buffer.getvalue(), threads)


# The exported step against the fused torch step on random inputs (float rounding: ~1e-6).
_CACHE_TOLERANCE = 1e-4


def _step_cache_path(model: Polycepta, cache_dir: Path | None) -> Path:
    """The cached export of ``model``'s step: named by its weights, settings, torch, opset."""
    import hashlib
    import json

    from polycepta.embedding.backbone import backbone_fingerprint
    from polycepta.embedding.weights import user_cache_dir

    key = hashlib.sha256(
        json.dumps(
            [backbone_fingerprint(model), model.config.to_dict(), torch.__version__, ONNX_OPSET],
            default=str,
        ).encode()
    ).hexdigest()[:16]
    return (cache_dir or user_cache_dir() / "onnx") / f"polycepta_step_{key}.onnx"


def _step_parity(session, model: Polycepta) -> float:
    """Max absolute difference of a session's (x_hat, h_new, gate) from the fused step's."""
    return _session_difference(session, FusedStep(model.eval()), model, n=5, seed=0)


def _session_difference(session, reference, model: Polycepta, n: int, seed: int) -> float:
    """Max absolute difference between an onnxruntime step session and ``reference`` (a torch
    step, (x, h) -> outputs in the session's order) on n random (x, h)."""
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(n, model.config.d_feature, generator=gen)
    h = torch.randn(n, model.config.state_width, generator=gen)
    with torch.no_grad():
        want = reference(x, h)
    got = session.run(None, {"x": x.numpy(), "h": h.numpy()})
    return max(float(np.abs(g - w.numpy()).max()) for g, w in zip(got, want, strict=True))


def script_step(model: Polycepta) -> torch.jit.ScriptModule:
    """TorchScript of the step (eval mode); same outputs as eager."""
    return torch.jit.script(_Step(model.eval()).eval())


def export_torchscript(model: Polycepta, path: str | Path) -> Path:
    """Write the scripted step to ``path`` atomically; returns the path."""
    with atomic_write(path) as tmp:
        script_step(model).save(str(tmp))
    return Path(path)


def export_onnx(model: Polycepta, path: str | Path) -> Path:
    """Write an ONNX graph with inputs (x (n, d_f), h (n, w)) and outputs (x_hat, h_new)."""
    with atomic_write(path) as tmp:
        _write_onnx_step(model, str(tmp), with_gate=False)
    return Path(path)


def check_onnx(model: Polycepta, path: str | Path, n: int = 7, seed: int = 0) -> float:
    """Max absolute difference between onnxruntime and torch on random inputs."""
    try:
        import onnxruntime as ort
    except ImportError as exc:
        raise PolyceptaError("onnxruntime is not installed: pip install 'polycepta[onnx]'") from exc
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return _session_difference(session, model.eval().step, model, n, seed)
