"""The GPU checks, in one run of a few minutes on a machine with an NVIDIA GPU.

1. Embedding parity: the shipped backbone's embeddings of real MOT16-09 detection crops
   (random pixels when the data is absent) on ``--device cuda`` against the CPU, for torch and
   (when onnxruntime has its CUDA provider) onnxruntime; the largest absolute difference must
   stay within ``--tolerance`` (1e-4; embeddings are of order 1).
2. Speed: crops per second of ``embed_crops`` at batch sizes 1, 16 (about a frame's
   detections) and 64 on each device and runtime (torch.cuda.synchronize before each clock).
3. One ``train-reid`` step on the GPU against the CPU (loss of the same batch, seconds).
4. Tracking: ``polycepta track`` of TUD-Campus with the reid cue on cuda and on cpu; how many
   result rows are identical (float differences may flip a rare association).

Prints a Markdown table and writes ``--json`` (default gpu_check.json). Exit status 1 when a
parity check fails, 0 otherwise; without a GPU it says so and exits 2.

    python bench/gpu_check.py [--tolerance 1e-4] [--seconds 3] [--json gpu_check.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from bench_embedder import FRAMES_FOR_CROPS, load_frames
from paths import data_root
from polycepta.devices import onnx_cuda_available
from polycepta.embedding.backbone import load_backbone
from polycepta.embedding.crops import crop_batch
from polycepta.embedding.embedder import TorchEmbedder, cached_onnx_embedder, crop_for

BATCHES = (1, 16, 64)


def _crops(backbone) -> torch.Tensor:
    """(n >= 64, 3, h, w) normalised crops of real detections (or random pixels)."""
    frames, _, source = load_frames(FRAMES_FOR_CROPS)
    crop = crop_for(backbone)
    batches = [crop_batch(image, boxes, crop)[0] for image, boxes in frames]
    print(f"crops: {source}")
    return torch.cat(batches)


def _embedders(backbone, onnx_dir: Path) -> dict:
    out = {
        "torch cpu": TorchEmbedder(backbone, threads=None, device="cpu"),
        "torch cuda": TorchEmbedder(backbone, device="cuda"),
    }
    out["onnx cpu"] = cached_onnx_embedder(backbone, cache_dir=onnx_dir, device="cpu")
    if onnx_cuda_available():
        out["onnx cuda"] = cached_onnx_embedder(backbone, cache_dir=onnx_dir, device="cuda")
    return out


def _crops_per_second(embedder, crops: torch.Tensor, batch: int, seconds: float) -> float:
    chunk = crops[:batch]
    for _ in range(3):
        embedder.embed_crops(chunk)
    runs, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        embedder.embed_crops(chunk)  # returns numpy: the GPU work is finished
        runs += 1
    return runs * batch / (time.perf_counter() - start)


def _train_step(device: str) -> tuple[float, float]:
    """(loss, seconds) of one batch-hard step of the ReID network on ``device``."""
    from polycepta.train.reid_backbone import ReidNetwork, reid_loss
    from polycepta.train.reid_config import ReidTrainConfig

    config = ReidTrainConfig()
    torch.manual_seed(0)
    network = ReidNetwork(load_backbone(random_init=True), 16).to(device).train()
    batch = torch.randn(64, 3, *config.input_size, generator=torch.Generator().manual_seed(0))
    labels = torch.arange(16).repeat_interleave(4)
    start = time.perf_counter()
    loss, _ = reid_loss(network, batch.to(device), labels.to(device), config)
    loss.backward()
    if device == "cuda":
        torch.cuda.synchronize()
    return float(loss.detach()), time.perf_counter() - start


def _track(device: str, out: Path) -> Path | None:
    seq = data_root() / "MOT15" / "train" / "TUD-Campus"
    if not seq.is_dir():
        return None
    command = [sys.executable, "-m", "polycepta.cli", "track", str(seq), "--out", str(out)]
    subprocess.run([*command, "--device", device, "--quiet"], check=True)
    return out / "TUD-Campus.txt"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tolerance", type=float, default=1e-4, help="parity bound (default 1e-4)")
    p.add_argument("--seconds", type=float, default=3.0, help="per speed figure (default 3)")
    p.add_argument("--json", type=Path, default=Path("gpu_check.json"), help="results file")
    args = p.parse_args()
    if not torch.cuda.is_available():
        print("no CUDA GPU visible to torch: nothing to check here")
        return 2
    report: dict = {
        "gpu": torch.cuda.get_device_name(0),
        "torch": torch.__version__,
        "machine": platform.platform(),
        "onnx_cuda": onnx_cuda_available(),
    }
    backbone = load_backbone()
    crops = _crops(backbone)
    with tempfile.TemporaryDirectory() as tmp:
        embedders = _embedders(backbone, Path(tmp))
        reference = embedders["torch cpu"].embed_crops(crops)
        report["parity"] = {
            name: float(np.abs(e.embed_crops(crops) - reference).max())
            for name, e in embedders.items()
        }
        report["crops_per_second"] = {
            name: {b: _crops_per_second(e, crops, b, args.seconds) for b in BATCHES}
            for name, e in embedders.items()
        }
        report["train_step"] = {d: _train_step(d) for d in ("cpu", "cuda")}
        cpu, cuda = _track("cpu", Path(tmp) / "cpu"), _track("cuda", Path(tmp) / "cuda")
        if cpu is not None:
            a, b = cpu.read_text().splitlines(), cuda.read_text().splitlines()
            same = sum(x == y for x, y in zip(a, b, strict=False))
            report["tracking"] = {"rows_cpu": len(a), "rows_cuda": len(b), "identical": same}
    args.json.write_text(json.dumps(report, indent=2))
    _print(report, args.tolerance)
    failed = [n for n, d in report["parity"].items() if d > args.tolerance]
    return 1 if failed else 0


def _print(report: dict, tolerance: float) -> None:
    print(f"\n{report['gpu']}, torch {report['torch']}\n")
    print("| embedder | max abs diff vs torch cpu | " + " | ".join(
        f"crops/s @ {b}" for b in BATCHES) + " |")  # fmt: skip
    print("|---|---|" + "---|" * len(BATCHES))
    for name, diff in report["parity"].items():
        speeds = report["crops_per_second"][name]
        mark = "ok" if diff <= tolerance else "FAIL"
        cells = " | ".join(f"{speeds[b]:.0f}" for b in BATCHES)
        print(f"| {name} | {diff:.2e} ({mark}) | {cells} |")
    for device, (loss, seconds) in report["train_step"].items():
        print(f"train-reid step on {device}: loss {loss:.5f}, {seconds:.3f} s")
    if "tracking" in report:
        t = report["tracking"]
        print(f"TUD-Campus: {t['identical']} of {t['rows_cpu']} result rows identical on cuda")


if __name__ == "__main__":
    sys.exit(main())
