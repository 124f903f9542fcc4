"""Where the networks run: ``--device cpu | cuda | auto`` for the embedder and the trainers.

CPU is the default and what CI tests. ``cuda`` (or ``cuda:N``) is refused with a one-line
message where torch sees no GPU, rather than failing deep inside the first forward pass;
``auto`` is the first GPU when torch sees one, else the CPU. onnxruntime runs on a GPU through
its CUDA execution provider (the ``onnxruntime-gpu`` wheel), checked the same way.
"""

from __future__ import annotations

import argparse

from polycepta.structures import PolyceptaError

DEVICES = ("cpu", "cuda", "auto")
DEFAULT_DEVICE = "cpu"
ONNX_CUDA_PROVIDER = "CUDAExecutionProvider"
ONNX_CPU_PROVIDER = "CPUExecutionProvider"


def resolve_device(spec: str = DEFAULT_DEVICE):
    """The torch device of ``cpu``, ``cuda``, ``cuda:N`` or ``auto``.

    Raises:
        PolyceptaError: an unknown name, or a GPU asked for where torch sees none (the
            message says why: a CPU-only torch build, or no driver / no visible device).
    """
    import torch

    name = str(spec).strip().lower()
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cpu":
        return torch.device("cpu")
    if name != "cuda" and not name.startswith("cuda:"):
        raise PolyceptaError(f"unknown device {spec!r}; choose one of {', '.join(DEVICES)}")
    if not torch.cuda.is_available():
        why = (
            f"this torch ({torch.__version__}) is a CPU-only build"
            if torch.version.cuda is None
            else "torch sees no GPU (no NVIDIA driver, or CUDA_VISIBLE_DEVICES hides them)"
        )
        raise PolyceptaError(f"--device {spec}: no CUDA GPU: {why}; use --device cpu")
    try:
        device = torch.device(name)
    except RuntimeError as exc:  # "cuda:x"
        raise PolyceptaError(f"unknown device {spec!r}: {exc}") from None
    if device.index is not None and device.index >= torch.cuda.device_count():
        raise PolyceptaError(
            f"--device {spec}: there are {torch.cuda.device_count()} GPUs (cuda:0 ...)"
        )
    return device


def onnx_providers(device) -> list[str]:
    """onnxruntime's execution providers for a torch device: the CPU one, or CUDA's first
    (CPU after it, for the few operators CUDA's provider lacks).

    Raises:
        PolyceptaError: a GPU device where onnxruntime has no CUDA provider.
    """
    if getattr(device, "type", str(device)) != "cuda":
        return [ONNX_CPU_PROVIDER]
    if not onnx_cuda_available():
        raise PolyceptaError(
            "--backend onnx on a GPU needs onnxruntime's CUDA provider (pip install "
            "onnxruntime-gpu instead of onnxruntime), or use --backend torch"
        )
    index = getattr(device, "index", None) or 0
    return [(ONNX_CUDA_PROVIDER, {"device_id": index}), ONNX_CPU_PROVIDER]


def onnx_cuda_available() -> bool:
    """Whether onnxruntime imports and offers its CUDA execution provider."""
    try:
        import onnxruntime as ort
    except ImportError:
        return False
    return ONNX_CUDA_PROVIDER in ort.get_available_providers()


def add_device_arg(p: argparse.ArgumentParser, what: str) -> None:
    """``--device`` for a command; ``what`` says what runs there ("where ... runs")."""
    p.add_argument(
        "--device",
        choices=DEVICES,
        default=DEFAULT_DEVICE,
        help=f"{what} (default {DEFAULT_DEVICE}; auto: the first GPU when torch sees one, "
        "else the CPU; cuda is refused where there is no GPU)",
    )
