"""Configuration of ReID backbone training (``polycepta train-reid``), apart from the training
code so that the command line builds its options without loading torch."""

from __future__ import annotations

from dataclasses import dataclass, field

from polycepta.fields import option_field as _field
from polycepta.structures import PolyceptaError


@dataclass(frozen=True)
class AugmentConfig:
    """The training augmentations (applied per image).

    flip: probability of a horizontal flip. pad: zero-padding (pixels per 256 rows of input,
    scaled with the input height) before a random crop back to size. erase: probability of
    random erasing (Zhong et al., 2020) of a rectangle of ``erase_area`` of the image with
    aspect in [erase_aspect, 1 / erase_aspect], filled with the ImageNet mean (0 after
    normalisation).
    """

    flip: float = 0.5
    pad: int = 10
    erase: float = 0.5
    erase_area: tuple[float, float] = (0.02, 0.4)
    erase_aspect: float = 0.3


OBJECTIVES = ("bnneck", "paper")
_WARMUP_START = 0.1  # learning rate at step 0, as a fraction of lr


@dataclass(frozen=True)
class ReidTrainConfig:
    """A ReID training run. Defaults are the shipped backbone's recipe (docs/reid.md); each
    field's ``help`` is its ``train-reid`` option's help."""

    objective: str = _field(
        "bnneck", "bnneck (ID loss + batch-hard triplet) or paper (L_f on pairs)", OBJECTIVES
    )
    input_size: tuple[int, int] = _field((128, 64), "crop height and width")
    last_stride: int = _field(1, "stride of the last strided block (1: a finer last map)")
    epochs: int = _field(60, "training epochs (each sees every image about once)")
    identities: int = _field(16, "P: identities per batch")
    images: int = _field(4, "K: images per identity in a batch (paper: always 2)")
    lr: float = _field(3.5e-4, "Adam learning rate after the warm-up")
    weight_decay: float = _field(5e-4, "Adam weight decay")
    warmup_epochs: int = _field(10, "linear warm-up from 0.1 lr over this many epochs")
    decay_at: tuple[float, ...] = _field(
        (0.6, 0.85), "fractions of the epochs where the learning rate is multiplied by --decay"
    )
    decay: float = _field(0.1, "learning-rate factor at each --decay-at")
    label_smoothing: float = _field(0.1, "label smoothing of the identity loss")
    margin: float = _field(0.3, "batch-hard triplet margin")
    tau_f: float = _field(0.1, "temperature of the paper's L_f (--objective paper)")
    seed: int = _field(0, "seed of the classifier, sampling and augmentation")
    augment: AugmentConfig = field(default_factory=AugmentConfig)

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise PolyceptaError(f"unknown objective {self.objective!r}: one of {OBJECTIVES}")

    @property
    def k(self) -> int:
        return 2 if self.objective == "paper" else self.images

    def lr_at(self, epoch_float: float) -> float:
        """Learning rate at a fractional epoch (0-based): warm-up, then step decay."""
        if epoch_float < self.warmup_epochs:
            ramp = epoch_float / self.warmup_epochs
            return self.lr * (_WARMUP_START + (1 - _WARMUP_START) * ramp)
        drops = sum(epoch_float >= f * self.epochs for f in self.decay_at)
        return self.lr * self.decay**drops
