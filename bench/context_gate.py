"""Fit the context-aware memory gate (ours) over a trained cell and write the model.

    python bench/context_gate.py --out OUT.pt [--model CELL.pt] [--leave-out SEQ] [--cache-dir C]

Objects: the public detections covering annotated people in every sequence's first half
(``train/context_fit.py``), except the sequence ``--leave-out`` names (leave one sequence
out). The cell and backbone stay frozen; only the gate (the agreement and seven features of
the observation's context) and the readout are fitted, for association with the memory alone
as the estimate (what ``--cue polycepta`` reads). Prints the fitted weights and the gate over
a grid of coverage and detection score; ``--plot`` draws them.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from paths import data_root
from polycepta.appearance.checkpoint import load_polycepta, save_checkpoint
from polycepta.embedding.embedder import make_embedder
from polycepta.tracking.observation import GATE_FEATURES
from polycepta.train.config import MemoryFitConfig
from polycepta.train.context_fit import context_cell, detection_objects, gate_table
from polycepta.train.dataset import sequence_folders
from polycepta.train.memory_fit import fit_memory


def gate_at(cell, agreement: float, **features: np.ndarray) -> np.ndarray:
    """The gate at ``agreement`` for arrays of context features given by name (as in
    GATE_FEATURES, spaces and symbols as underscores: coverage, in_front, one_minus_score);
    the features not given are clean (0)."""
    names = {"one_minus_score": "1 - score"}
    n = len(next(iter(features.values())))
    context = torch.zeros(n, len(GATE_FEATURES))
    for key, values in features.items():
        column = GATE_FEATURES.index(names.get(key, key))
        context[:, column] = torch.as_tensor(values, dtype=torch.float32)
    inputs = torch.cat([torch.full((n, 1), agreement), context], dim=1)
    with torch.no_grad():
        return torch.sigmoid(cell.memory_gate(inputs)).flatten().numpy()


def plot_gate(cells: dict, path: Path) -> None:
    """Per cell (a row, titled by its key): the gate against coverage (by a box behind, by a
    box in front) and against the detection score, at three agreements."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cover, score = np.linspace(0, 1, 21), np.linspace(0.5, 1.0, 21)
    fig, rows = plt.subplots(len(cells), 2, figsize=(9, 3.2 * len(cells)), squeeze=False)
    for (title, cell), axes in zip(cells.items(), rows, strict=True):
        for agreement, colour in ((0.6, "C0"), (0.8, "C1"), (0.95, "C2")):
            behind = gate_at(cell, agreement, coverage=cover)
            front = gate_at(cell, agreement, coverage=cover, in_front=cover)
            axes[0].plot(cover, behind, color=colour, label=f"box behind, cos {agreement}")
            axes[0].plot(cover, front, "--", color=colour, label=f"box in front, cos {agreement}")
            axes[1].plot(score, gate_at(cell, agreement, one_minus_score=1 - score),
                         color=colour, label=f"cos(X_t, M) {agreement}")  # fmt: skip
        axes[0].set_xlabel("fraction of the box another detection covers")
        axes[1].set_xlabel("detection score (uncovered box)")
        axes[0].set_ylabel("memory gate g (weight of the crop)")
        axes[0].set_title(title, fontsize=9, loc="left")
        for ax in axes:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=data_root())
    parser.add_argument("--model", type=Path, help="the cell to fit over (default: shipped)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--leave-out", help="a sequence whose objects do not train")
    parser.add_argument("--cache-dir", type=Path)
    parser.add_argument("--steps", type=int, default=MemoryFitConfig.steps)
    parser.add_argument("--gaps", type=int, nargs="+", default=list(MemoryFitConfig.gaps),
                        help="frames ahead the memory must still pick its object out")  # fmt: skip
    parser.add_argument("--plot", type=Path, help="write the gate's plot here (PNG)")
    parser.add_argument("--context-only", action="store_true",
                        help="fit the context's weights alone over the cell's gate of the "
                        "agreement (its rate and agreement weight stay)")  # fmt: skip
    parser.add_argument("--clean-targets", type=float, metavar="COVER",
                        help="compare the memory only with later crops covered less than "
                        "COVER by other detections (its object's clean views)")  # fmt: skip
    args = parser.parse_args()
    torch.set_num_threads(1)
    started = time.perf_counter()
    model, meta = load_polycepta(args.model)
    embedder = make_embedder("auto", None, threads=2)
    folders = [f for f in sequence_folders([args.data]) if f.name != args.leave_out]
    objects, contexts = detection_objects(folders, embedder, "train", cache_dir=args.cache_dir)
    print(f"{len(objects)} detector-crop objects, {sum(map(len, objects))} appearances")
    cell = context_cell(model)
    if args.context_only:  # zero gradients: Adam leaves the rate and agreement weight alone
        cell.memory_gate.bias.register_hook(torch.zeros_like)
        cell.memory_gate.weight.register_hook(lambda g: torch.cat([0 * g[:, :1], g[:, 1:]], 1))
    targets = None
    if args.clean_targets is not None:
        cover = GATE_FEATURES.index("coverage")
        targets = {key: c[:, cover] < args.clean_targets for key, c in contexts.items()}
    config = MemoryFitConfig(steps=args.steps, gaps=tuple(args.gaps))
    losses = fit_memory(cell, objects, config, contexts=contexts, read="memory", targets=targets)
    fit = {"steps": args.steps, "gaps": args.gaps, "first_loss": losses[:1],
           "last_loss": losses[-1:], "objects": len(objects), "boxes": "det", "read": "memory",
           "left_out": args.leave_out, "gate": gate_table(cell),
           "context_only": args.context_only, "clean_targets": args.clean_targets}  # fmt: skip
    save_checkpoint(args.out, cell, **{**meta, "memory_fit": fit})
    print(f"fitted in {time.perf_counter() - started:.0f} s; loss {losses[0]:.4f} -> "
          f"{losses[-1]:.4f}")  # fmt: skip
    for name, weight in gate_table(cell).items():
        print(f"  {name:30s} {weight:+.3f}")
    for feature, values in (("coverage", (0, 0.5, 1)), ("in_front", (0, 0.5, 1)),
                            ("one_minus_score", (0.0, 0.2, 0.4))):  # fmt: skip
        gates = gate_at(cell, 0.8, **{feature: np.array(values, np.float32)})
        print(f"  gate at cos 0.8 by {feature} {values}: " + " ".join(f"{g:.3f}" for g in gates))
    if args.plot:
        plot_gate({f"gate fitted for association ({args.out.name})": cell}, args.plot)


if __name__ == "__main__":
    main()
