"""State-evolution steps per second of the Polycepta cell: eager, TorchScript and onnxruntime
side by side, for the paper's cell, the cell with the gated memory and the memory whose gate
reads the observation's context.

    python bench/bench_states.py [--threads 1] [--seconds 0.5] [--profile N]

One "step" advances n objects by one frame: (x (n, 576), h (n, w)) -> (x_hat, h, gate), as the
state bank runs it (w = 24, 600 with the memory, 607 with the context gate). Two onnxruntime
graphs: the cell's equations exported as written (spectra as DFT matrices), and the fused form
the state bank runs (polycepta.appearance.fused: same numbers, fewer operators). "floor" is one bare
(n, 576) x (576, 72) product, the step's input projection alone: no form of the step can beat
it, and it says how fast this machine is (the same code ran 2.5x faster on another day).
Variants run round-robin per size, so a busy machine slows them alike; the ratios are the
figures to compare. ``--profile N`` instead prints where the fused step's time goes at n = N:
onnxruntime's own profiler, kernel time per operator type (the profiler slows every kernel,
so read the shares).
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import io
import json
import tempfile
import time
import warnings
from pathlib import Path

import torch
from torch import nn

from polycepta.appearance.model import Polycepta, PolyceptaConfig
from polycepta.appearance.states import _onnx_step, _scripted_step
from polycepta.embedding.embedder import ONNX_OPSET, onnx_session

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


class _Equations(nn.Module):
    def __init__(self, cell: Polycepta):
        super().__init__()
        self.cell = cell

    def forward(self, x, h):
        return self.cell.step_with_gate(x, h)


def _session(module: nn.Module, width: int, inputs=("x", "h")):
    buffer = io.BytesIO()
    shapes = {"x": (4, 576), "h": (4, width)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module.eval(),
            tuple(torch.randn(*shapes[name]) for name in inputs),
            buffer,
            input_names=list(inputs),
            dynamic_axes={name: {0: "n"} for name in inputs},
            opset_version=ONNX_OPSET,
            dynamo=False,
        )
    session = onnx_session(buffer.getvalue(), threads=1)
    return lambda x, h: session.run(None, {k: v for k, v in (("x", x), ("h", h)) if k in inputs})


def equations_step(model: Polycepta):
    """The cell's step_with_gate exported as written (its spectra as DFT matrices)."""
    twin = Polycepta(dataclasses.replace(model.config, spectral="dft"))
    twin.load_state_dict(model.state_dict())
    return _session(_Equations(twin), model.config.state_width)


def floor_step():
    """The bare input projection, (n, 576) -> (n, 72), as one onnxruntime Gemm."""
    return _session(nn.Linear(576, 72), 24, inputs=("x",))


def operator_profile(model: Polycepta, n: int, runs: int = 300) -> tuple[float, dict]:
    """The fused step at n objects under onnxruntime's profiler: (mean microseconds per run,
    {operator type: (microseconds per run, nodes)}), operators by time, largest first."""
    import onnxruntime as ort

    from polycepta.appearance.export import _write_onnx_step

    buffer = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _write_onnx_step(model, buffer, with_gate=True)
    options = ort.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = 1
    options.enable_profiling = True
    with tempfile.TemporaryDirectory() as tmp:
        options.profile_file_prefix = str(Path(tmp) / "step")
        session = ort.InferenceSession(buffer.getvalue(), options, ["CPUExecutionProvider"])
        feeds = {"x": torch.randn(n, 576).numpy(), "h": torch.zeros(n, model.config.state_width)}
        feeds["h"] = feeds["h"].numpy()
        for _ in range(runs):
            session.run(None, feeds)
        events = json.loads(Path(session.end_profiling()).read_text())
    total = [e["dur"] for e in events if e.get("name") == "model_run"]
    spent, nodes = collections.defaultdict(float), collections.Counter()
    for e in events:
        if e.get("cat") == "Node" and e["name"].endswith("_kernel_time"):
            spent[e["args"]["op_name"]] += e["dur"]
            nodes[e["args"]["op_name"]] += 1
    table = {op: (spent[op] / len(total), nodes[op] // len(total)) for op in spent}
    ordered = dict(sorted(table.items(), key=lambda item: -item[1][0]))
    return sum(total) / len(total), ordered


def print_profile(n: int) -> None:
    print(f"fused step at n = {n}, onnxruntime profiler (1 thread)")
    print("| cell | operator | nodes | us per step | share of kernel time |")
    print("|---|---|---|---|---|")
    for memory in ("none", "gated"):
        run_us, table = operator_profile(Polycepta(PolyceptaConfig(memory=memory)).eval(), n)
        kernels = sum(us for us, _ in table.values())
        for op, (us, count) in table.items():
            print(f"| {memory} | {op} | {count} | {us:.1f} | {us / kernels:.0%} |")
        print(f"| {memory} | all kernels / whole run | | {kernels:.0f} / {run_us:.0f} | |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seconds", type=float, default=0.5)
    parser.add_argument("--profile", type=int, metavar="N", help="per-operator profile at n = N")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.profile:
        print_profile(args.profile)
        return
    print(f"threads={args.threads}  torch {torch.__version__}")
    print(
        "| cell | n | eager | TorchScript | ort equations | ort fused (bank) | fused / equations "
        "| floor (input projection alone) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    floor = floor_step()
    cells = {}
    kinds = (("none", "agreement"), ("gated", "agreement"), ("gated", "context"))
    for memory, gate_inputs in kinds:
        model = Polycepta(PolyceptaConfig(memory=memory, memory_gate_inputs=gate_inputs)).eval()
        name = memory if gate_inputs == "agreement" else f"{memory}, context gate"
        cells[name] = (model, _variants(model, floor))
    for n in SIZES:  # the cells side by side at each size: a busy machine slows them alike
        for name, (model, variants) in cells.items():
            x, h = torch.randn(n, 576), torch.randn(n, model.config.state_width)
            rates = {k: steps_per_second(f, x, h, args.seconds) for k, f in variants.items()}
            print(
                f"| {name} | {n} | {rates['eager']:,.0f} | {rates['torchscript']:,.0f} | "
                f"{rates['equations']:,.0f} | **{rates['fused']:,.0f}** | "
                f"{rates['fused'] / rates['equations']:.2f} | {rates['floor']:,.0f} |",
                flush=True,
            )


def _variants(model: Polycepta, floor) -> dict:
    """Every runtime of ``model``'s step, and the floor, as (x, h) -> outputs."""
    fused, equations = _onnx_step(model), equations_step(model)
    return {
        "eager": model.step_with_gate,
        "torchscript": _scripted_step(model),
        "equations": lambda x, h, run=equations: run(x.numpy(), h.numpy()),
        "fused": lambda x, h, run=fused: run(x.numpy(), h.numpy()),
        "floor": lambda x, h: floor(x.numpy(), None),
    }


if __name__ == "__main__":
    main()
