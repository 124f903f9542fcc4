"""`polycepta export`: the Polycepta step as TorchScript or ONNX."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="export the Polycepta step to TorchScript or ONNX",
        description=(
            "Export the step (x (n, 576), h (n, w)) -> (x_hat (n, 576), h (n, w)) of a trained "
            "Polycepta model: w = 24 for the paper's cell, 600 with the appearance memory "
            "(the shipped model: its state row is [H_t, M_t]; the width is printed). The "
            "appearance state is an explicit input and output, so the caller (a C++ tracker, "
            "say) keeps one state row per track, zeros for a new track."
        ),
    )
    p.add_argument("--model", type=Path, help="checkpoint to export (default: the shipped model)")
    p.add_argument(
        "--format",
        choices=("torchscript", "onnx"),
        default="torchscript",
        help="export format (default torchscript)",
    )
    p.add_argument("--out", type=Path, help="output file (default: polycepta_step.pt / .onnx)")
    p.add_argument(
        "--no-check", action="store_true", help="skip comparing the export with eager PyTorch"
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import torch

    from polycepta.appearance.checkpoint import load_polycepta
    from polycepta.appearance.export import check_onnx, export_onnx, export_torchscript

    model, _ = load_polycepta(args.model)
    suffix = ".onnx" if args.format == "onnx" else ".pt"
    out = args.out or Path(f"polycepta_step{suffix}")
    if args.format == "onnx":
        export_onnx(model, out)
        if not args.no_check:
            print(f"onnxruntime vs torch: max abs difference {check_onnx(model, out):.2e}")
    else:
        export_torchscript(model, out)
        if not args.no_check:
            loaded = torch.jit.load(str(out))
            x, h = torch.randn(5, model.config.d_feature), torch.randn(5, model.config.state_width)
            with torch.no_grad():
                diff = (loaded(x, h)[0] - model.step(x, h)[0]).abs().max().item()
            print(f"TorchScript vs eager: max abs difference {diff:.2e}")
    width = model.config.state_width
    print(f"wrote {out}: x (n, {model.config.d_feature}), h (n, {width}) -> x_hat, h")
    return 0
