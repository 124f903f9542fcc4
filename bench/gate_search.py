"""Fit the context gate for tracking itself: a coordinate search on the training halves.

    python bench/gate_search.py --out OUT.pt [--leave-out SEQ] [--cache-dir C]

The gradient fit (``context_gate.py``: association of detector crops, appearance alone)
opens the gate to about 0.17 whatever the recipe, and the tracker then behaves like a moving
average at 0.83 (docs/results.md). Here the gate's nine numbers (rate, agreement, the seven
context features) start at the shipped gate of the agreement alone and are moved one at a
time, a step up or down and on in the direction that helps, keeping a move when the tracker
on the training halves (every sequence's first half but ``--leave-out``'s) scores a higher
HOTA - 0.05 x ID switches (a switch is worth 0.05 HOTA points). One pass over the numbers.
``--grid``: instead the rate and one weight shared by coverage, cover from in front and
motion's disagreement, over a 3 x 3 grid, chosen as the baselines are (HOTA, then switches).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import warnings
from pathlib import Path

import torch

from paths import data_root
from polycepta.appearance.checkpoint import load_polycepta, save_checkpoint
from polycepta.appearance.states import AppearanceStateBank
from polycepta.embedding.cache import build_cache
from polycepta.eval.metrics import evaluate
from polycepta.io.mot import load_sequence, write_results
from polycepta.tracking.build import AppearanceOptions, PrecomputedEmbedder, build_embedder
from polycepta.tracking.config import TrackerConfig
from polycepta.tracking.cues import PolyceptaCue
from polycepta.tracking.observation import GATE_FEATURES
from polycepta.tracking.sequence import track_sequence
from polycepta.tracking.tracker import Tracker
from polycepta.train.context_fit import context_cell, set_gate
from tune_tracker import halves

NAMES = ("bias", "agreement", *GATE_FEATURES)
SWITCH_COST = 0.05  # HOTA points one ID switch is worth to the search
MAX_WALK = 3  # steps one number may walk in one direction


class Scorer:
    """The training halves, embedded once; ``score(cell)`` tracks them with the cell."""

    def __init__(self, data: Path, work: Path, leave_out: str | None, cache_dir):
        cut = Path(tempfile.gettempdir()) / "halves"  # where tune_tracker cuts them too
        folders = [f for f in halves(data, cut, "train") if f.name != leave_out]
        self.folders, self.work = folders, work
        embedder = build_embedder(AppearanceOptions(cue="reid"))
        self.sequences = []
        for folder in folders:
            seq = load_sequence(folder, with_gt=False)
            cached = build_cache(seq, embedder, cache_dir, include_det=True, progress=False)
            self.sequences.append(
                (seq, PrecomputedEmbedder(cached.det, embedder.crop, embedder.fingerprint))
            )
        self.calls = 0

    def score(self, cell) -> tuple[float, int]:
        """(combined HOTA, ID switches) of the polycepta cue with ``cell`` on the halves."""
        self.calls += 1
        out = self.work / f"run{self.calls}"
        bank = AppearanceStateBank(cell, runtime="torchscript")  # no export per candidate
        for seq, pre in self.sequences:
            with warnings.catch_warnings():  # the moving-average notice of the start point
                warnings.simplefilter("ignore")
                cue = PolyceptaCue(pre, bank)
            tracker = Tracker(TrackerConfig(), cue, seq.info.frame_rate)  # clears the bank
            table = track_sequence(seq, tracker, progress=False)
            write_results(out / f"{seq.info.name}.txt", table)
        c = evaluate(self.folders, {"p": out}).combined("p")
        return round(float(c["HOTA"]), 1), int(c["IDSW"])


def _get(cell, name: str) -> float:
    if name == "bias":
        return float(cell.memory_gate.bias.detach())
    return float(cell.memory_gate.weight.detach()[0, NAMES.index(name) - 1])


def merit(score: tuple[float, int]) -> float:
    """HOTA less SWITCH_COST per ID switch: what a move must raise."""
    return score[0] - SWITCH_COST * score[1]


def search(cell, scorer: Scorer, passes: int = 1) -> tuple[tuple[float, int], list]:
    """Coordinate search in place: each number tries a step up and down, and walks on in the
    direction that raises :func:`merit` (at most MAX_WALK steps); returns the best
    (HOTA, IDSW) and the accepted moves."""
    best = scorer.score(cell)
    print(f"start {best}", flush=True)
    moves = []
    for _ in range(passes):
        for name in NAMES:
            step = 0.5 if name in ("bias", "agreement") else 1.0
            for direction in (1.0, -1.0):
                walked = 0
                while walked < MAX_WALK:
                    start = _get(cell, name)
                    set_gate(cell, name, start + direction * step)
                    got = scorer.score(cell)
                    if merit(got) <= merit(best):
                        set_gate(cell, name, start)
                        break
                    best, walked = got, walked + 1
                    moves.append((name, _get(cell, name), got))
                    print(f"  {name} -> {_get(cell, name):+.2f}: {got}", flush=True)
                if walked:
                    break  # this direction helped: the other is not tried
    return best, moves


# The grid mode: the gate's rate and one weight shared by the features that say a crop shows
# more than its person (covered, covered from in front, off motion's prediction), so that
# less of such a crop gets in; the agreement weight 0. Chosen like the baselines' momentum.
GRID_BIAS = (-3.0, -2.5, -2.0)  # rates 0.047, 0.076, 0.12 for a clean crop
GRID_WEIGHT = (0.0, -3.0, -6.0)
GRID_FEATURES = ("coverage", "in_front", "1 - motion_iou")


def grid(cell, scorer: Scorer, features=GRID_FEATURES) -> tuple[tuple[float, int], list]:
    """Every (rate, shared weight) of the grid; ``cell`` is left at the best (HOTA first,
    then fewer switches, as the baselines are chosen); returns its score and every row."""
    rows = []
    set_gate(cell, "agreement", 0.0)
    for bias in GRID_BIAS:
        for weight in GRID_WEIGHT:
            set_gate(cell, "bias", bias)
            for name in features:
                set_gate(cell, name, weight)
            rows.append((bias, weight, scorer.score(cell)))
            print(f"  rate bias {bias:+.1f}, weight {weight:+.1f}: {rows[-1][2]}", flush=True)
    bias, weight, best = max(rows, key=lambda r: (r[2][0], -r[2][1]))
    set_gate(cell, "bias", bias)
    for name in features:
        set_gate(cell, name, weight)
    return best, rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=data_root())
    parser.add_argument("--model", type=Path, help="the cell to search over (default: shipped)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--leave-out", help="a sequence whose half does not score")
    parser.add_argument("--cache-dir", type=Path)
    parser.add_argument("--passes", type=int, default=1)
    parser.add_argument("--grid", action="store_true", help="the (rate, weight) grid instead")
    parser.add_argument("--grid-features", default=",".join(GRID_FEATURES),
                        help="the features sharing the grid's weight, comma-separated")  # fmt: skip
    args = parser.parse_args()
    torch.set_num_threads(1)
    model, meta = load_polycepta(args.model)
    cell = context_cell(model).eval()
    with tempfile.TemporaryDirectory() as tmp:
        scorer = Scorer(args.data, Path(tmp), args.leave_out, args.cache_dir)
        features = tuple(args.grid_features.split(","))
        if args.grid:
            best, moves = grid(cell, scorer, features)
        else:
            best, moves = search(cell, scorer, args.passes)
    gate = {name: _get(cell, name) for name in NAMES}
    how = "grid" if args.grid else "coordinate"
    fit = {"search": f"{how}, tracking on the training halves", "left_out": args.leave_out,
           "best_training": best, "moves": moves, "gate": gate, "runs": scorer.calls}  # fmt: skip
    save_checkpoint(args.out, cell, **{**meta, "memory_fit": fit})
    print(json.dumps(gate, indent=1))
    print(f"training halves: HOTA {best[0]}, IDSW {best[1]} after {scorer.calls} runs")


if __name__ == "__main__":
    main()
