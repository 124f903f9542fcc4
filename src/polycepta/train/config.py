"""How to train the Polycepta cell (``TrainConfig``); each field's help is its ``polycepta
train`` option's help, so defaults are written once, here."""

from __future__ import annotations

from dataclasses import dataclass

from polycepta.fields import option_field as _field
from polycepta.structures import PolyceptaError

SAMPLERS = ("copresent", "lockstep")
SELECTIONS = ("switches", "margin")


@dataclass(frozen=True)
class TrainConfig:
    """How to train; defaults chosen on the training halves (see README, Training). The
    shipped model's recipe is :data:`polycepta.train.presets.PRESETS` ``["shipped"]``."""

    epochs: int = _field(5, "training epochs")
    sampler: str = _field(
        "copresent",
        "copresent: batches of the objects present in one frame (hard negatives); lockstep: "
        "the paper's batches of objects from anywhere",
        SAMPLERS,
    )
    batch_size: int = _field(32, "objects per lock-step batch (co-present batches are frames)")
    window: int = _field(8, "steps of truncated back-propagation through time")
    max_gap: int = _field(1, "targets up to this many appearances ahead (1 = next appearance)")
    lr: float = _field(1e-3, "AdamW learning rate")
    weight_decay: float = _field(1e-4, "AdamW weight decay")
    grad_clip: float = _field(1.0, "gradient norm clip")
    tau_f: float = _field(0.07, "temperature of the contrastive loss L_f")
    tau_h: float = _field(
        24.0, "temperature of L_orth; = d_s makes H H^T / tau_h cosine-like (H is LayerNormed)"
    )
    use_orthogonality: bool = _field(
        True, "the orthogonality loss L_orth (no: ablation)", aliases={"--no-orth": False}
    )
    state_erasure: bool = _field(
        True,
        "State-Erasure Learning: zero the states at every epoch (no: ablation)",
        aliases={"--no-erasure": False},
    )
    validation_gaps: tuple[int, ...] = _field((1, 30), "validation gaps k, in appearances")
    # The mean margin can rise while switches rise too (easy pairs get easier, hard ones
    # harder), and switches are what a tracker pays for.
    select_by: str = _field(
        "switches",
        "keep the epoch with the fewest appearance-only validation switches summed over the "
        "gaps (ties broken by margin), or with the best mean margin D1 - D2",
        SELECTIONS,
    )
    symmetric_loss: bool = _field(
        False,
        "L_f over rows and columns: estimates against appearances and back",
        aliases={"--symmetric": True},
    )
    prediction_weight: float = _field(
        0.0,
        "weight of the balanced prediction loss L_p = 1 - cos(X_hat, X_t+k) beside L_f and "
        "L_orth (0: the paper's objective)",
    )
    seed: int = _field(0, "seed of the initial weights and the sampling")

    def __post_init__(self) -> None:
        if self.select_by not in SELECTIONS:
            raise PolyceptaError(f"unknown selection {self.select_by!r}: switches or margin")
        if self.sampler not in SAMPLERS:
            raise PolyceptaError(f"unknown sampler {self.sampler!r}: copresent or lockstep")
        if self.prediction_weight < 0:
            raise PolyceptaError(f"prediction_weight must be >= 0, got {self.prediction_weight}")
        if self.epochs < 0 or self.window < 1 or self.max_gap < 1:
            raise PolyceptaError("epochs >= 0, window >= 1 and max_gap >= 1 are required")
        if not self.validation_gaps or min(self.validation_gaps) < 1:
            raise PolyceptaError(
                f"validation_gaps: one or more gaps >= 1, got {list(self.validation_gaps)}"
            )
        if self.batch_size < 2:
            raise PolyceptaError(
                f"batch_size must be >= 2 (contrastive pairs), got {self.batch_size}"
            )


@dataclass(frozen=True)
class MemoryFitConfig:
    """gaps: frames ahead the readout is fitted for; tau: softmax temperature of the
    similarities; steps: full-batch Adam steps at learning rate lr (a fixed count: nothing is
    selected on validation)."""

    gaps: tuple[int, ...] = (1, 3, 8, 15, 30)
    tau: float = 0.05
    steps: int = 60
    lr: float = 0.05

    def __post_init__(self) -> None:
        if not self.gaps or min(self.gaps) < 1 or self.steps < 0 or self.tau <= 0:
            raise PolyceptaError("memory fit: gaps >= 1, steps >= 0 and tau > 0 are required")
