"""Named training recipes: ``polycepta train --preset NAME`` and ``bench/make_default_model.py``.

A recipe is the cell's :class:`TrainConfig` and, when the recipe fits one, the appearance
memory's :class:`MemoryFitConfig` (ours; fitted over the trained cell afterwards).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from polycepta.structures import PolyceptaError
from polycepta.train.config import MemoryFitConfig, TrainConfig


@dataclass(frozen=True)
class Recipe:
    """train: the cell's training; memory: the memory fit over it (None: no memory)."""

    train: TrainConfig
    memory: MemoryFitConfig | None = None

    def changes(self) -> dict:
        """The training fields this recipe sets away from the TrainConfig defaults."""
        defaults = TrainConfig()
        return {
            f.name: getattr(self.train, f.name)
            for f in dataclasses.fields(TrainConfig)
            if getattr(self.train, f.name) != getattr(defaults, f.name)
        }


# The shipped model (src/polycepta/models/MODEL_CARD.md): the paper's L_f and L_orth, symmetric,
# plus the prediction loss L_p (weight 3, targets up to 5 appearances ahead; docs/experiments.md,
# "Training objective"), then the memory fitted over the best cell.
PRESETS: dict[str, Recipe] = {
    "shipped": Recipe(
        TrainConfig(epochs=5, lr=1e-3, symmetric_loss=True, prediction_weight=3.0, max_gap=5),
        MemoryFitConfig(),
    ),
}


def preset(name: str) -> Recipe:
    """The recipe called ``name``; unknown names are refused with the known ones."""
    try:
        return PRESETS[name]
    except KeyError:
        raise PolyceptaError(
            f"unknown preset {name!r}: one of {', '.join(sorted(PRESETS))}"
        ) from None
