"""State-evolution steps per second of the Polycepta cell, eager vs TorchScript, side by side.

    python bench/bench_states.py [--threads 2] [--seconds 0.5]

One "step" advances n objects by one frame: (x (n, 576), h (n, 24)) -> (x_hat, h).
"""

from __future__ import annotations

import argparse
import time

import torch

from polycepta.appearance.export import script_step
from polycepta.appearance.model import Polycepta

SIZES = (1, 16, 64, 256, 1024)


def steps_per_second(fn, x, h, seconds: float) -> float:
    with torch.no_grad():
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
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=0.5)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model = Polycepta().eval()
    variants = {
        "eager": model.step,
        "torchscript": torch.jit.freeze(script_step(model)),
    }
    print(f"threads={args.threads}  torch {torch.__version__}")
    print(f"{'n':>6} | {'eager steps/s':>14} | {'script steps/s':>14} | script/eager")
    for n in SIZES:
        x, h = torch.randn(n, 576), torch.randn(n, 24)
        rates = {k: steps_per_second(f, x, h, args.seconds) for k, f in variants.items()}
        print(
            f"{n:>6} | {rates['eager']:>14,.0f} | {rates['torchscript']:>14,.0f} | "
            f"{rates['torchscript'] / rates['eager']:.2f}"
        )


if __name__ == "__main__":
    main()
