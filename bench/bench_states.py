"""State-evolution steps per second of the Polycepta cell: eager, TorchScript and onnxruntime
side by side, for the paper's cell and the cell with the gated memory.

    python bench/bench_states.py [--threads 1] [--seconds 0.5]

One "step" advances n objects by one frame: (x (n, 576), h (n, w)) -> (x_hat, h, gate), as the
state bank runs it (w = 24, or 600 with the memory). Variants run round-robin per size, so a
busy machine slows them alike; the ratios are the figures to compare.
"""

from __future__ import annotations

import argparse
import time

import torch

from polycepta.appearance.model import Polycepta, PolyceptaConfig
from polycepta.appearance.states import _onnx_step, _scripted_step

SIZES = (1, 16, 64, 256)


def steps_per_second(fn, x, h, seconds: float) -> float:
    with torch.inference_mode():
        for _ in range(20):
            fn(x, h)
        count, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            for _ in range(10):
                fn(x, h)
            count += 10
        return count / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seconds", type=float, default=0.5)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"threads={args.threads}  torch {torch.__version__}")
    print("| cell | n | eager steps/s | TorchScript | onnxruntime | ort / script |")
    print("|---|---|---|---|---|---|")
    for memory in ("none", "gated"):
        model = Polycepta(PolyceptaConfig(memory=memory)).eval()
        session = _onnx_step(model)  # takes NumPy arrays, as the state bank holds them
        variants = {
            "eager": model.step_with_gate,
            "torchscript": _scripted_step(model),
            "onnxruntime": lambda x, h, run=session: run(x.numpy(), h.numpy()),
        }
        for n in SIZES:
            x, h = torch.randn(n, 576), torch.randn(n, model.config.state_width)
            rates = {k: steps_per_second(f, x, h, args.seconds) for k, f in variants.items()}
            ratio = rates["onnxruntime"] / rates["torchscript"]
            print(
                f"| {memory} | {n} | {rates['eager']:,.0f} | {rates['torchscript']:,.0f} | "
                f"{rates['onnxruntime']:,.0f} | {ratio:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
