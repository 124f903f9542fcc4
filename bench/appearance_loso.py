"""Leave one sequence out: the shipped recipe retrained without a sequence, scored on all of it.

    python bench/appearance_loso.py [--data ../shared/data] [--leave-out NAME ...]
        [--out runs/loso] [--boxes gt|det] [--cache-dir D] [--refit-memory]

For each left-out sequence S, the cell is trained with the shipped preset on the halves of
every other sequence (first halves train, second halves choose the epoch, as
``bench/make_default_model.py``), the memory is fitted over it on the same training halves,
and the estimates are scored on every frame of S: the memory cell's readout per gap, the
paper's cell (memory off), the raw embedding, its moving average at 0.9 and at the momentum
that switches least on the fold's training objects. Switches, similarity and margin at gaps
1, 15 and 30, per fold and summed. Models go to OUT/S.pt and are reused when present (delete
them to retrain; ``--refit-memory`` keeps their cells and fits the memory again, as the
package's memory is today). Nothing of S is seen by any choice of its fold.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from paths import data_root
from polycepta.appearance.cells import without_memory
from polycepta.appearance.checkpoint import load_polycepta
from polycepta.appearance.model import Polycepta, PolyceptaConfig
from polycepta.data.quality import ema_estimates, quality_report, raw_estimates
from polycepta.embedding.embedder import make_embedder
from polycepta.train.dataset import DataConfig, load_training_data
from polycepta.train.loop import train_polycepta
from polycepta.train.memory_fit import add_memory_to_checkpoint, memory_report
from polycepta.train.presets import PRESETS

RECIPE = PRESETS["shipped"]
GAPS = (1, 15, 30)
MOMENTA = (0.5, 0.7, 0.8, 0.9, 0.95)  # candidate EMA momenta, chosen on the fold's training
# The sequences long enough for a 30-frame gap; the 30-frame MOT16 cuts always train.
LEAVE_OUT = ("MOT16-09", "PETS09-S2L1", "TUD-Campus", "TUD-Stadtmitte")


def best_momentum(objects) -> float:
    """The EMA momentum with the fewest switches summed over the gaps, on ``objects``."""

    def switches(m: float) -> int:
        report = quality_report(objects, ema_estimates(objects, m), GAPS)
        return sum(report[f"gap{g}"]["switches"] for g in GAPS)

    return min(MOMENTA, key=switches)


def train_fold(out: Path, train, validation, metadata: dict, refit_memory: bool) -> Path:
    """The shipped recipe on one fold's objects -> the memory cell's checkpoint."""
    if out.exists():
        if refit_memory:
            add_memory_to_checkpoint(out, train, validation, RECIPE.memory)
        return out
    config = RECIPE.train
    torch.manual_seed(config.seed)
    train_polycepta(Polycepta(PolyceptaConfig()), train, validation, config, out, metadata)
    add_memory_to_checkpoint(out, train, validation, RECIPE.memory)
    out.with_suffix(".last.pt").unlink(missing_ok=True)
    return out


def score_fold(model: Polycepta, momentum: float, objects) -> dict[str, dict]:
    """{estimate name: quality report} on the left-out sequence's objects."""
    paper = without_memory(model)
    return {
        "memory": memory_report(model, objects, GAPS),
        "paper cell": memory_report(paper, objects, GAPS),
        "raw": quality_report(objects, raw_estimates(objects), GAPS),
        "EMA 0.9": quality_report(objects, ema_estimates(objects, 0.9), GAPS),
        f"EMA {momentum} (train)": quality_report(objects, ema_estimates(objects, momentum), GAPS),
    }


def show(title: str, rows: dict[str, dict]) -> None:
    print(f"\n{title}\n")
    print("| estimate | " + " | ".join(f"k={g} sim / margin / switches" for g in GAPS) + " |")
    print("|---|" + "---|" * len(GAPS))
    for name, report in rows.items():
        cells = [report[f"gap{g}"] for g in GAPS]
        print(
            f"| {name} | "
            + " | ".join(
                f"{c['similarity']:.3f} / {c['margin']:.3f} / {c['switches']}" for c in cells
            )
            + " |",
            flush=True,
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=data_root())
    parser.add_argument("--leave-out", nargs="+", default=list(LEAVE_OUT))
    parser.add_argument("--out", type=Path, default=Path("runs/loso"))
    parser.add_argument("--boxes", choices=("gt", "det"), default="gt", help="scored boxes")
    parser.add_argument("--cache-dir", type=Path)
    parser.add_argument(
        "--refit-memory", action="store_true", help="fit the memory of existing fold models again"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)  # the cell is dispatch-bound: one thread is faster
    embedder = make_embedder("auto", None, threads=2)
    halves = load_training_data([args.data], embedder, DataConfig(cache_dir=args.cache_dir))
    full = load_training_data(
        [args.data], embedder, DataConfig(split="none", boxes=args.boxes, cache_dir=args.cache_dir)
    ).train
    args.out.mkdir(parents=True, exist_ok=True)
    totals: dict[str, dict] = {}
    for name in args.leave_out:
        started = time.perf_counter()
        train = [o for o in halves.train if o.scene != name]
        validation = [o for o in halves.validation if o.scene != name]
        held = [o for o in full if o.scene == name]
        if not held:
            raise SystemExit(f"no objects of {name} under {args.data}")
        metadata = {"left_out": name, "backbone_fingerprint": embedder.fingerprint}
        path = train_fold(args.out / f"{name}.pt", train, validation, metadata, args.refit_memory)
        model, _ = load_polycepta(path)
        momentum = best_momentum(train)
        rows = score_fold(model.eval(), momentum, held)
        show(f"{name} left out ({len(held)} objects, {time.perf_counter() - started:.0f} s)", rows)
        for row, report in rows.items():
            key = "EMA (train)" if row.endswith("(train)") else row
            total = totals.setdefault(key, {f"gap{g}": 0 for g in GAPS})
            for g in GAPS:
                total[f"gap{g}"] += report[f"gap{g}"]["switches"]
    print("\nSwitches summed over the left-out sequences:\n")
    print("| estimate | " + " | ".join(f"k={g}" for g in GAPS) + " |")
    print("|---|" + "---|" * len(GAPS))
    for row, total in totals.items():
        print(f"| {row} | " + " | ".join(str(total[f"gap{g}"]) for g in GAPS) + " |")


if __name__ == "__main__":
    main()
